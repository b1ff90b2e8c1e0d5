"""`python -m parity`: lock-step parity of jaxhighway against highway-env on configs x seeds.

Runs in float64 (or float32 with --float32, to see where float32 first departs from
highway-env). Prints a table and writes it as JSON and Markdown. Examples:

    python -m parity --seeds 20
    python -m parity --suite highway-v0 multi-agent --seeds 200 --out parity/results
    python -m parity --config my_config.json --env-id highway-v0 --seeds 50
    python -m parity --bit-exact --seeds 200
    python -m parity --suite merge-v0 merge-v1 --policy random lanes --seeds 200
    python -m parity --suite roundabout-v0 roundabout-v1 --bit-exact --seeds 200
    python -m parity --suite two-way-v0 u-turn-v0 u-turn-v1 --policy random lanes --seeds 200
    python -m parity --suite highway-linear highway-mixture --bit-exact --seeds 200
    python -m parity --suite merge-linear roundabout-mixture --bit-exact --seeds 200

With --bit-exact, jaxhighway rounds as NumPy does (`jaxhighway.make(..., bit_exact=True)`)
and the table's errors should all read 0.
"""

import argparse
import json
import os
import sys
import time

import jax

from jaxhighway.numerics import BIT_EXACT_XLA_FLAG

BIT_EXACT = "--bit-exact" in sys.argv[1:]
if BIT_EXACT:
    # Read by XLA when the backend starts (first computation), so set before that.
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " " + BIT_EXACT_XLA_FLAG

# Decided before any array exists: jax_enable_x64 cannot change afterwards.
jax.config.update("jax_enable_x64", "--float32" not in sys.argv[1:])

from jaxhighway import multi_agent_config  # noqa: E402
from parity.lockstep import run_episode  # noqa: E402

MULTI_AGENT = multi_agent_config(3, 10)
FLOAT32 = "--float32" in sys.argv[1:]
# float32 per-step tolerances of the reference note (section 12.7); float64 ones by default.
TOLERANCES = (
    {"atol_position": 5e-3, "atol_obs": 1e-4, "atol_reward": 1e-5, "obs_reward_stop": False}
    if FLOAT32
    else {"atol_position": 1e-6, "atol_obs": 1e-6, "atol_reward": 1e-9}
)
# The four traffic classes of jaxhighway.behaviors in equal fractions.
NETWORK_V0_IDS = ("merge-v0", "roundabout-v0", "exit-v0", "two-way-v0", "u-turn-v0")
# fmt: off
EVERY_GRID_FEATURE = ["presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "cos_d",
                      "sin_d", "long_off", "lat_off", "ang_off", "on_road"]
# fmt: on
# A rotated 12 x 12 grid of 3 m cells as an image, the on-road layer second.
ALIGNED_GRID = {
    "type": "OccupancyGrid",
    "features": ["presence", "on_road", "vx"],
    "grid_size": [[-18, 18], [-18, 18]],
    "grid_step": [3, 3],
    "align_to_vehicle_axes": True,
    "as_image": True,
}
DYNAMICAL = {"type": "ContinuousAction", "dynamical": True}
# 5 x 5 actions over [-5, 5] m/s2 x [-pi/4, pi/4] rad (the default ranges).
DISCRETE_ACTION = {"type": "DiscreteAction", "actions_per_axis": 5}
EQUAL_MIXTURE = {"IDMVehicle": 1, "LinearVehicle": 1, "AggressiveVehicle": 1, "DefensiveVehicle": 1}
SUITE = {
    "highway-v0": ("highway-v0", {}),
    "highway-fast-v0": ("highway-fast-v0", {}),
    "multi-agent": ("highway-v0", MULTI_AGENT),
    "3-lanes-dense": (
        "highway-v0",
        {"lanes_count": 3, "vehicles_count": 30, "vehicles_density": 1.5, "initial_lane_id": 1},
    ),
    "5-lanes-2hz": (
        "highway-fast-v0",
        {"lanes_count": 5, "policy_frequency": 2, "ego_spacing": 1.2, "duration": 20},
    ),
    # Two controlled vehicles with a single-agent action and observation: highway-env
    # drives, observes and rewards the first only; the second keeps its targets.
    "2-controlled-single-action": ("highway-v0", {"controlled_vehicles": 2, "vehicles_count": 10}),
    # The TimeToCollision observation (3 x 3 x 10 grid at 1 Hz), single- and multi-agent.
    "highway-ttc": ("highway-v0", {"observation": {"type": "TimeToCollision"}}),
    "multi-agent-ttc": (
        "highway-v0",
        {
            **MULTI_AGENT,
            "observation": {
                "type": "MultiAgentObservation",
                "observation_config": {"type": "TimeToCollision"},
            },
        },
    ),  # fmt: skip
    # The OccupancyGrid observation: highway-env's default grid (presence, vx, vy, on_road;
    # 11 x 11 cells of 5 m), single- and multi-agent; its documented example (7 vehicle
    # features, x/y normalised and mapped back); a grid in the observer's axes as uint8.
    "highway-occupancy": ("highway-v0", {"observation": {"type": "OccupancyGrid"}}),
    "multi-agent-occupancy": (
        "highway-v0",
        {
            **MULTI_AGENT,
            "observation": {
                "type": "MultiAgentObservation",
                "observation_config": {"type": "OccupancyGrid"},
            },
        },
    ),  # fmt: skip
    "highway-fast-occupancy": (
        "highway-fast-v0",
        {
            "observation": {
                "type": "OccupancyGrid",
                "vehicles_count": 15,
                "features": ["presence", "x", "y", "vx", "vy", "cos_h", "sin_h"],
                "features_range": {
                    "x": [-100, 100],
                    "y": [-100, 100],
                    "vx": [-20, 20],
                    "vy": [-20, 20],
                },
                "grid_size": [[-27.5, 27.5], [-27.5, 27.5]],
                "grid_step": [5, 5],
            }
        },
    ),  # fmt: skip
    "highway-fast-occupancy-aligned": ("highway-fast-v0", {"observation": ALIGNED_GRID}),
    # OccupancyGrid on road networks: the default grid, and every feature (raw, as an
    # image) on the roundabout's circular lanes, a rotated one on merge's sine lane.
    **{
        f"{env_id.removesuffix('-v0')}-occupancy": (
            env_id,
            {"observation": {"type": "OccupancyGrid"}},
        )
        for env_id in NETWORK_V0_IDS
    },
    "roundabout-occupancy-every-feature": (
        "roundabout-v0",
        {
            "observation": {
                "type": "OccupancyGrid",
                "features": EVERY_GRID_FEATURE,
                "features_range": {"x": [-50, 50], "long_off": [0, 1000]},
                "grid_size": [[-25, 25], [-12, 12]],
                "grid_step": [2.5, 4],
                "clip": False,
                "as_image": True,
            }
        },
    ),  # fmt: skip
    "merge-occupancy-aligned": ("merge-v0", {"observation": ALIGNED_GRID}),
    # LidarObservation: 16 sectors of 60 m, single- and multi-agent; 32 unnormalised ones.
    "highway-lidar": ("highway-v0", {"observation": {"type": "LidarObservation"}}),
    "multi-agent-lidar": (
        "highway-v0",
        {
            **MULTI_AGENT,
            "observation": {
                "type": "MultiAgentObservation",
                "observation_config": {"type": "LidarObservation"},
            },
        },
    ),  # fmt: skip
    "highway-fast-lidar": (
        "highway-fast-v0",
        {
            "observation": {
                "type": "LidarObservation",
                "cells": 32,
                "maximum_range": 40,
                "normalize": False,
            }
        },
    ),  # fmt: skip
    # Traffic behaviour models (jaxhighway.behaviors), each on highway-v0, and a mixture of
    # the four (highway-env's traffic remixed after its reset, parity.mixed_traffic).
    **{
        f"highway-{name.removesuffix('Vehicle').lower()}": (
            "highway-v0",
            {"other_vehicles_type": f"highway_env.vehicle.behavior.{name}"},
        )
        for name in ("LinearVehicle", "AggressiveVehicle", "DefensiveVehicle")
    },
    "highway-mixture": ("highway-v0", {"other_vehicles_mixture": EQUAL_MIXTURE}),
    "multi-agent-mixture": ("highway-v0", {**MULTI_AGENT, "other_vehicles_mixture": EQUAL_MIXTURE}),
    # The same on every road network (merge, exit and two-way keep the class constants,
    # the roundabout randomises all its traffic, u-turn its first vehicle).
    **{
        f"{env_id.removesuffix('-v0')}-{name.removesuffix('Vehicle').lower()}": (
            env_id,
            {"other_vehicles_type": f"highway_env.vehicle.behavior.{name}"},
        )
        for env_id in NETWORK_V0_IDS
        for name in ("LinearVehicle", "AggressiveVehicle", "DefensiveVehicle")
    },
    **{
        f"{env_id.removesuffix('-v0')}-mixture": (env_id, {"other_vehicles_mixture": EQUAL_MIXTURE})
        for env_id in NETWORK_V0_IDS
    },
    # ContinuousAction / DiscreteAction: the controlled vehicles are kinematic Vehicles.
    "highway-continuous": ("highway-v0", {"action": {"type": "ContinuousAction"}}),
    "highway-continuous-limits": (
        "highway-v0",
        {
            "action": {
                "type": "ContinuousAction",
                "speed_range": [15, 28],
                "acceleration_range": [-6, 4],
                "lateral": False,
            }
        },
    ),  # fmt: skip
    "highway-discrete-action": ("highway-v0", {"action": DISCRETE_ACTION}),
    "multi-agent-continuous": (
        "highway-v0",
        {
            **MULTI_AGENT,
            "action": {"type": "MultiAgentAction", "action_config": {"type": "ContinuousAction"}},
        },
    ),  # fmt: skip
    # dynamical=True: BicycleVehicles (tyre friction, RK4).
    "highway-dynamical": ("highway-v0", {"action": DYNAMICAL}),
    "multi-agent-dynamical": (
        "highway-v0",
        {**MULTI_AGENT, "action": {"type": "MultiAgentAction", "action_config": DYNAMICAL}},
    ),
    "exit-dynamical": ("exit-v0", {"action": DYNAMICAL}),
    # Road networks (highway-env has no multi-agent merge: single agent only).
    "merge-v0": ("merge-v0", {}),
    "merge-v1": ("merge-v1", {}),
    "merge-generic-v0": ("merge-generic-v0", {}),
    "merge-generic-v1": ("merge-generic-v1", {}),
    # Dense enough that some traffic vehicles find no spot in 10 tries (absent slots).
    "merge-generic-dense": (
        "merge-generic-v0",
        {
            "lanes_count": 1,
            "vehicles_count": 12,
            "before_merge_length": 60,
            "converge_merge_length": 40,
            "parallel_merge_length": 40,
        },
    ),  # fmt: skip
    "merge-ttc": ("merge-v0", {"observation": {"type": "TimeToCollision"}}),
    "merge-generic-ttc": (
        "merge-generic-v1",
        {"observation": {"type": "TimeToCollision"}, "lanes_count": 3, "vehicles_count": 8},
    ),
    "roundabout-v0": ("roundabout-v0", {}),
    "roundabout-v1": ("roundabout-v1", {}),
    "roundabout-generic-v0": ("roundabout-generic-v0", {}),
    "roundabout-generic-v1": ("roundabout-generic-v1", {}),
    "roundabout-generic-dense": (
        "roundabout-generic-v0",
        {"roundabout_lanes": 1, "vehicles_count": 25},
    ),
    "exit-v0": ("exit-v0", {}),
    "exit-v1": ("exit-v1", {}),
    # highway-env drives several controlled vehicles on exit-v0 itself.
    "exit-multi-agent": ("exit-v0", multi_agent_config(3, None, "exit-v0")),
    # TimeToCollision along the observers' routes.
    "roundabout-ttc": ("roundabout-v0", {"observation": {"type": "TimeToCollision"}}),
    "exit-ttc": ("exit-v0", {"observation": {"type": "TimeToCollision"}}),
    "two-way-v0": ("two-way-v0", {}),
    "two-way-kinematics": ("two-way-v0", {"observation": {"type": "Kinematics"}}),
    "u-turn-v0": ("u-turn-v0", {}),
    "u-turn-v1": ("u-turn-v1", {}),
    "u-turn-kinematics": ("u-turn-v0", {"observation": {"type": "Kinematics"}}),
    # Kinematic controlled vehicles on road networks. merge-v0's and roundabout-v0's
    # rewards test `action in [0, 2]`, which highway-env can evaluate for a 1-axis
    # ContinuousAction only; two-way-v0's reward reads an MDP speed_index (refused).
    "merge-discrete-action": ("merge-v0", {"action": DISCRETE_ACTION}),
    "merge-continuous-longitudinal": (
        "merge-v0",
        {"action": {"type": "ContinuousAction", "lateral": False}},
    ),
    "roundabout-discrete-action": ("roundabout-v0", {"action": DISCRETE_ACTION}),
    "roundabout-continuous-steering": (
        "roundabout-v0",
        {"action": {"type": "ContinuousAction", "longitudinal": False}},
    ),
    "exit-continuous": ("exit-v0", {"action": {"type": "ContinuousAction"}}),
    "exit-discrete-action": ("exit-v0", {"action": DISCRETE_ACTION}),
    "exit-multi-agent-continuous": (
        "exit-v0",
        {
            **multi_agent_config(3, None, "exit-v0"),
            "action": {"type": "MultiAgentAction", "action_config": {"type": "ContinuousAction"}},
        },
    ),  # fmt: skip
    "u-turn-continuous": (
        "u-turn-v0",
        {"observation": {"type": "Kinematics"}, "action": {"type": "ContinuousAction"}},
    ),
    "u-turn-discrete-action": (
        "u-turn-v0",
        {"observation": {"type": "Kinematics"}, "action": DISCRETE_ACTION},
    ),
    # LidarObservation on road networks (merge-v0's obstacle is traced too).
    "merge-lidar": ("merge-v0", {"observation": {"type": "LidarObservation"}}),
    "roundabout-lidar": ("roundabout-v0", {"observation": {"type": "LidarObservation"}}),
    "exit-lidar": ("exit-v0", {"observation": {"type": "LidarObservation"}}),
    "two-way-lidar": ("two-way-v0", {"observation": {"type": "LidarObservation"}}),
    "u-turn-lidar": ("u-turn-v0", {"observation": {"type": "LidarObservation"}}),
}


def run_config(name, env_id, config, seeds, policy, seed0, until_truncated, max_steps=None):
    results = []
    start = time.time()
    for i, seed in enumerate(range(seed0, seed0 + seeds)):
        results.append(
            run_episode(
                env_id,
                config,
                seed,
                policy,
                until_truncated=until_truncated,
                bit_exact=BIT_EXACT,
                max_steps=max_steps,
                **TOLERANCES,
            )
        )
        r = results[-1]
        status = "ok" if r.first_divergence is None else f"DIVERGED at step {r.first_divergence}"
        if r.first_over_tolerance is not None:
            status += f" (over tolerance from step {r.first_over_tolerance})"
        print(f"  [{name}] seed {seed} ({i + 1}/{seeds}): {r.steps} steps, {status}", flush=True)
        if r.first_divergence is not None or r.first_over_tolerance is not None:
            for m in r.mismatches[:3]:
                print(f"      {m}", flush=True)
    diverged = [r for r in results if r.first_divergence is not None]
    row = {
        "config": name + (" (bit-exact)" if BIT_EXACT else ""),
        "dtype": str(jax.dtypes.canonicalize_dtype(float)),
        "bit_exact": BIT_EXACT,
        "env_id": env_id,
        "policy": policy,
        "seeds": seeds,
        "steps": sum(r.steps for r in results),
        "crashed_episodes": sum(r.terminated_step is not None for r in results),
        "wall_s": round(time.time() - start, 1),
        **{
            f"max_{f}_error": max(r.max_errors[f] for r in results)
            for f in ("position", "speed", "heading", "obs", "reward")
        },
        "over_tolerance_seeds": [r.seed for r in results if r.first_over_tolerance is not None],
        # Every compared field equal to the bit at every step.
        "bit_identical_seeds": sum(
            r.first_divergence is None and not any(r.max_errors.values()) for r in results
        ),
        "diverged_seeds": [r.seed for r in diverged],
        "first_divergence_steps": [r.first_divergence for r in diverged],
    }
    return row


def to_markdown(rows):
    head = (
        "| config | policy | seeds | steps | crashes | max pos err [m] | max speed err | "
        "max heading err | max obs err | max reward err | seeds over tol | "
        "discrete divergences | first divergence | bit-identical seeds |"
    )
    lines = [head, "|" + "---|" * 14]
    for r in rows:
        lines.append(
            f"| {r['config']} | {r['policy']} | {r['seeds']} | {r['steps']} | "
            f"{r['crashed_episodes']} | {r['max_position_error']:.1e} | "
            f"{r['max_speed_error']:.1e} | {r['max_heading_error']:.1e} | "
            f"{r['max_obs_error']:.1e} | {r['max_reward_error']:.1e} | "
            f"{len(r['over_tolerance_seeds'])} | {len(r['diverged_seeds'])} | "
            f"{r['first_divergence_steps'] or '-'} | {r['bit_identical_seeds']} |"
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m parity", description=__doc__.split("\n")[0])
    p.add_argument(
        "--suite",
        nargs="*",
        default=list(SUITE),
        choices=list(SUITE),
        help="named configs to run (default: all)",
    )
    p.add_argument("--config", help="JSON file with a highway-env config dict (adds a row)")
    p.add_argument("--env-id", default="highway-v0", help="env id for --config")
    p.add_argument("--seeds", type=int, default=10, help="seeds per config")
    p.add_argument("--seed0", type=int, default=0, help="first seed")
    p.add_argument(
        "--policy",
        nargs="*",
        default=["random"],
        choices=["random", "idle", "lanes", "gentle"],
        help="action sequences (each gives a row per config; 'gentle': ContinuousAction "
        "configs only)",
    )
    p.add_argument(
        "--until-truncated",
        action="store_true",
        help="keep stepping after the ego crashes, up to the time limit",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=300,
        help="stop an episode still running after this many steps (merge-v0 has no time "
        "limit; a kinematic ego may never reach its end)",
    )
    p.add_argument("--out", default="parity/results", help="directory for JSON and Markdown")
    p.add_argument(
        "--float32", action="store_true", help="run jaxhighway in float32 (default float64)"
    )
    p.add_argument(
        "--bit-exact",
        action="store_true",
        help="float64 with NumPy's rounding (jaxhighway.make(..., bit_exact=True))",
    )
    args = p.parse_args(argv)
    if args.bit_exact and args.float32:
        p.error("--bit-exact needs float64; drop --float32")
    configs = [(n, *SUITE[n]) for n in args.suite]
    if args.config:
        with open(args.config) as f:
            configs.append((os.path.basename(args.config), args.env_id, json.load(f)))
    rows = []
    os.makedirs(args.out, exist_ok=True)
    for name, env_id, config in configs:
        for policy in args.policy:
            print(f"{name} ({policy}): {env_id} {config}", flush=True)
            row = run_config(name, env_id, config, args.seeds, policy, args.seed0,
                             args.until_truncated, args.max_steps)  # fmt: skip
            rows.append(row)
            # Rewritten after every row, so that a long run keeps what it has measured.
            table = to_markdown(rows)
            with open(os.path.join(args.out, "parity.json"), "w") as f:
                json.dump(rows, f, indent=1)
            with open(os.path.join(args.out, "parity.md"), "w") as f:
                f.write(table + "\n")
    print(table)
    return 1 if any(r["diverged_seeds"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
