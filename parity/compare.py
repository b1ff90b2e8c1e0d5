"""Field-by-field comparison of jaxhighway and highway-env states, with precise messages."""

import dataclasses

import numpy as np

from jaxhighway.types import Vehicles

CONTINUOUS_FIELDS = ("position", "heading", "speed")
DISCRETE_FIELDS = ("lane_index", "target_lane_index", "crashed")


@dataclasses.dataclass
class StepComparison:
    """Differences at one env step.

    Attributes:
        errors: max |ours - reference| per continuous field (and "obs", "reward").
        mismatches: human-readable descriptions of discrete differences and of continuous
            differences above tolerance ("step 3, slot 7, lane_index: 2 vs 1").
    """

    errors: dict[str, float]
    mismatches: list[str]


def compare_vehicles(
    step: int, ours: Vehicles, ref: Vehicles, atol_position: float
) -> tuple[dict[str, float], list[str]]:
    """Max errors of the continuous fields and the list of per-slot mismatches."""
    errors, mismatches = {}, []
    for field in CONTINUOUS_FIELDS:
        a, b = np.asarray(getattr(ours, field)), np.asarray(getattr(ref, field))
        diff = np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)
        errors[field] = float(diff.max())
        for slot in np.nonzero(diff > atol_position)[0][:3]:
            mismatches.append(f"step {step}, slot {slot}, {field}: {a[slot]} vs {b[slot]}")
    for field in DISCRETE_FIELDS:
        a, b = np.asarray(getattr(ours, field)), np.asarray(getattr(ref, field))
        for slot in np.nonzero(a != b)[0][:3]:
            mismatches.append(f"step {step}, slot {slot}, {field}: {a[slot]} vs {b[slot]}")
    return errors, mismatches


def assert_same_state(step: int, ours: Vehicles, ref: Vehicles, atol: float = 1e-6) -> None:
    """Raise AssertionError naming step, slot, field and both values on any difference."""
    _, mismatches = compare_vehicles(step, ours, ref, atol)
    if mismatches:
        raise AssertionError("; ".join(mismatches))
