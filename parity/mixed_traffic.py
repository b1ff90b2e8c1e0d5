"""Mixed traffic in highway-env, for lock-step runs: highway-env draws every traffic
vehicle from one class (`other_vehicles_type`), so a mixture (`other_vehicles_mixture`,
jaxhighway's key) is set up after its reset by replacing each traffic vehicle with one of
the mixture's classes."""

from typing import Any

import numpy as np

from jaxhighway.behaviors import CLASS_PATHS, class_id


def mix_traffic(hw_env: Any, mixture: dict, seed: int) -> list[str]:
    """Give each traffic vehicle of a freshly reset highway-env env a class drawn from
    `mixture` ({class name or path: weight}) with a generator seeded by `seed`.

    The new vehicle keeps the old one's dynamic state (`create_from`: position, heading,
    speed, targets, route, timer), its collision flag and whether it changes lanes, and
    is randomised as highway-v0
    randomises its traffic (`randomize_behavior`, drawing from highway-env's generator).
    Returns the class names in `road.vehicles` order (controlled vehicles: "controlled").
    """
    from highway_env import utils

    weights = np.zeros(len(CLASS_PATHS))
    for name, weight in mixture.items():
        weights[class_id(name)] += weight
    classes = [utils.class_from_path(path) for path in CLASS_PATHS]
    rng = np.random.default_rng(seed)
    u = hw_env.unwrapped
    controlled = {id(v) for v in u.controlled_vehicles}
    names = []
    for i, old in enumerate(u.road.vehicles):
        if id(old) in controlled:
            names.append("controlled")
            continue
        cls = classes[rng.choice(len(classes), p=weights / weights.sum())]
        new = cls.create_from(old)
        new.check_collisions = old.check_collisions
        new.enable_lane_change = old.enable_lane_change  # exit-v0, two-way-v0: off
        new.randomize_behavior()
        u.road.vehicles[i] = new
        names.append(cls.__name__)
    return names


def use_class_parameters(hw_env: Any) -> None:
    """Undo `randomize_behavior` on the linear traffic of a reset highway-env env: each
    LinearVehicle (and subclass) gets its class's parameter vectors back, as
    jaxhighway's `randomize_behavior=False` keeps them. The IDM exponents stay drawn."""
    from highway_env.vehicle.behavior import LinearVehicle

    for v in hw_env.unwrapped.road.vehicles:
        if isinstance(v, LinearVehicle):
            v.ACCELERATION_PARAMETERS = type(v).ACCELERATION_PARAMETERS
            v.STEERING_PARAMETERS = type(v).STEERING_PARAMETERS
