"""Field-by-field comparison of jaxhighway and highway-env states, with precise messages."""

import jax
import numpy as np

from jaxhighway.types import Vehicles

CONTINUOUS_FIELDS = ("position", "heading", "speed")
DISCRETE_FIELDS = ("lane_index", "target_lane_index", "crashed")


def compare_vehicles(
    step: int, ours: Vehicles, ref: Vehicles, atol_position: float
) -> tuple[dict[str, float], list[str], list[str]]:
    """Max errors of the continuous fields, and the per-slot messages of continuous
    fields above tolerance and of discrete mismatches (lane, target lane, crashed).

    Absent slots (`Vehicles.present`, the last ones) are left out of either side; a
    different number of vehicles is a mismatch."""
    errors, over, mismatches = {}, [], []
    ours, ref = _placed(ours), _placed(ref)
    n_ours, n_ref = np.asarray(ours.speed).shape[0], np.asarray(ref.speed).shape[0]
    if n_ours != n_ref:
        mismatches.append(f"step {step}: {n_ours} vehicles vs {n_ref}")
        return {f: float("inf") for f in CONTINUOUS_FIELDS}, over, mismatches
    for field in CONTINUOUS_FIELDS:
        a, b = np.asarray(getattr(ours, field)), np.asarray(getattr(ref, field))
        diff = np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)
        errors[field] = float(diff.max())
        for slot in np.nonzero(diff > atol_position)[0][:3]:
            over.append(f"step {step}, slot {slot}, {field}: {a[slot]} vs {b[slot]}")
    for field in DISCRETE_FIELDS:
        a, b = np.asarray(getattr(ours, field)), np.asarray(getattr(ref, field))
        for slot in np.nonzero(a != b)[0][:3]:
            mismatches.append(f"step {step}, slot {slot}, {field}: {a[slot]} vs {b[slot]}")
    if ours.route is not None and ref.route is not None:
        for slot in range(np.asarray(ours.speed).shape[0]):
            a, b = _remaining(ours.route, slot), _remaining(ref.route, slot)
            if a != b:
                mismatches.append(f"step {step}, slot {slot}, route: {a} vs {b}")
    return errors, over, mismatches


def _placed(v: Vehicles) -> Vehicles:
    """The vehicles of the present slots (all where `present` is None)."""
    if v.present is None:
        return v
    keep = np.nonzero(np.asarray(v.present))[0]
    return jax.tree.map(lambda a: np.asarray(a)[keep], v.replace(present=None))


def _remaining(route, slot: int) -> list[tuple[int, int]]:
    """(road, lane id) of the elements of a vehicle's route not yet popped."""
    roads, ids = np.asarray(route.roads[slot]), np.asarray(route.lane_ids[slot])
    head = int(route.head[slot])
    return [(int(r), int(i)) for r, i in zip(roads[head:], ids[head:], strict=True) if r >= 0]
