"""What a controller is: a pair of pure functions, in the manner of optax's
``GradientTransformation``.

- ``init(gains, model, key) -> state``: the controller's own state at ``t = 0`` (ELM
  weights, an integrator, an observer; ``()`` for a static law). Work done once per
  rollout belongs here (the LQR gain is solved here).
- ``step(gains, model, state, x, t) -> (u, state, info)``: the force ``u`` (N) for the
  measured state ``x`` at time ``t``, held over the next sample, the next state, and a
  small pytree ``info`` of what the controller wants recorded (:class:`ControlInfo` for
  the built-in ones).

``gains`` is the controller's parameter pytree (traced); ``model`` is what the controller
knows of the world (:class:`Model`: its plant parameters, which are the nominal ones
unless it is told the true plant (SPEC §1), its sample time and its set-point). The
simulator carries ``state`` in the scan without looking inside it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from ipcjax.model.plant import PlantParams

__all__ = ["Model", "ControlInfo", "Controller"]


class Model(NamedTuple):
    """What a controller knows: its plant model, sample time and reference."""

    plant: PlantParams  # the controller's plant parameters (nominal by default, SPEC §1)
    dt: jax.Array  # shape=(), s: sample time (the ZOH period, SPEC §2)
    reference: jax.Array  # shape=(4,): set-point [x_ref, 0, 0, 0] (theta_d = 0)


class ControlInfo(NamedTuple):
    """What the built-in controllers report each sample."""

    S: jax.Array  # shape=(): second-level sliding variable, eq. (26) (nan without one)
    d_hat: jax.Array  # shape=(), N: estimate of the matched force disturbance (0 without)


InitFn = Callable[[Any, Model, jax.Array], Any]
StepFn = Callable[[Any, Model, Any, jax.Array, jax.Array], tuple[jax.Array, Any, Any]]


class Controller(NamedTuple):
    """A control law as data.

    Attributes:
        init: ``(gains, model, key) -> state``.
        step: ``(gains, model, state, x, t) -> (u, state, info)``.
        estimates_disturbance: ``info.d_hat`` is an estimate of the matched force
            disturbance, scored by the ``estimation_rms`` metric (SPEC §8).
        quick_init: ``init`` does no arithmetic whose rounding depends on how XLA compiles
            it (the ELM's features are hashed integers, scaled once), so the lane-block
            path may compile it for speed of compilation
            (:func:`ipcjax.sim.compile_options.start_compiler_options`) and run it over a
            whole block at once (:func:`ipcjax.sim.batch.block_start`). Leave it ``False`` when
            ``init`` solves equations: compiled that way, the float32 LQR gain moved the
            rollouts' metrics by up to 1.6e-4.
        block_layout: ``None``, or ``(state of a lane block) -> (state, vmap axes)``: the
            layout a lane block carries the state in, with the ``vmap`` axes of its lanes
            (:func:`ipcjax.sim.batch.block_run`; the block's states arrive with the lanes
            in front). ``step`` must accept that layout under ``vmap``
            (:func:`ipcjax.control.elm.lanes_last` for the ELM controllers).
    """

    init: InitFn
    step: StepFn
    estimates_disturbance: bool = False
    quick_init: bool = False
    block_layout: Callable[[Any], tuple[Any, Any]] | None = None
