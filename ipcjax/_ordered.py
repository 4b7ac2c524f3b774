"""Reductions whose rounding does not depend on the batch they run in."""

from __future__ import annotations

import jax

__all__ = ["ordered_sum"]


def ordered_sum(terms: jax.Array) -> jax.Array:
    """Sum over the last axis, left to right, as a chain of elementwise adds.

    Not ``@`` or ``jnp.sum``: XLA may reorder a reduction (and so round it differently)
    when the batch size changes, and a rollout's numbers must not depend on the chunk size
    it was run in (rollouts of sliding-mode loops amplify a last-bit difference).
    """
    total = terms[..., 0]
    for i in range(1, terms.shape[-1]):
        total = total + terms[..., i]
    return total
