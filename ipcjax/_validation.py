"""Boundary checks shared by every parameter pytree (STYLE habit 5).

A check runs only on concrete values: inside ``jit``/``vmap``/``grad`` the leaves are
tracers and the pytree is being rebuilt by JAX, not by a user, so nothing is checked.
Messages name the value and the allowed range, on one line.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["is_concrete", "check", "pytree_dataclass"]


def is_concrete(value) -> bool:
    """True for Python numbers, NumPy values and non-traced JAX arrays (and nests of them)."""
    leaves = jax.tree_util.tree_leaves(value)
    return bool(leaves) and all(
        isinstance(x, (int, float, np.ndarray, np.generic))
        or (isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer))
        for x in leaves
    )


def check(name: str, value, ok, allowed: str) -> None:
    """Raise ``ValueError("<name> = <value>: must be <allowed>")`` unless ``ok(value)``.

    ``value`` may be a batch (an array of candidate values); every element must pass.
    """
    arr = np.asarray(value, dtype=float)
    with np.errstate(invalid="ignore"):
        good = np.isfinite(arr) & np.asarray(ok(arr), dtype=bool)
    if not np.all(good):
        bad = arr[~good] if arr.ndim else arr
        shown = (
            np.array2string(np.asarray(bad).ravel()[:3], precision=6)
            if arr.ndim
            else f"{float(arr):g}"
        )
        raise ValueError(f"{name} = {shown}: must be {allowed}")


def pytree_dataclass(cls):
    """Freeze ``cls`` as a dataclass and register every field as a pytree child.

    Unflattening bypasses ``__init__`` (JAX rebuilds these with tracers and placeholders),
    so ``__post_init__`` validation runs only when a user constructs one.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = tuple(f.name for f in dataclasses.fields(cls))

    def flatten(obj):
        return tuple(getattr(obj, n) for n in names), None

    def unflatten(_, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children, strict=True):
            object.__setattr__(obj, n, c)
        return obj

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls
