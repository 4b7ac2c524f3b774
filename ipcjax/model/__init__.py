"""The physical model: plant (SPEC §1), one sample of integration and the failure test
(§2), scenarios (§7)."""

from ipcjax.model.failure import FAILURE_REASONS, Limits, failure
from ipcjax.model.integrate import INTEGRATORS, integrate
from ipcjax.model.plant import (
    AffineTerms,
    PlantParams,
    accelerations,
    affine_terms,
    energy,
    vector_field,
)
from ipcjax.model.scenarios import SCENARIOS, Scenario, disturbance, initial_state, scenario

__all__ = [
    "FAILURE_REASONS",
    "INTEGRATORS",
    "SCENARIOS",
    "AffineTerms",
    "Limits",
    "PlantParams",
    "Scenario",
    "accelerations",
    "affine_terms",
    "disturbance",
    "energy",
    "failure",
    "initial_state",
    "integrate",
    "scenario",
    "vector_field",
]
