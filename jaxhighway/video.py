"""Rollouts to frames to GIF/MP4 files.

- `rollout_frames`: one episode of a policy, rendered with `jaxhighway.render` inside a
  single jitted `lax.scan` (no auto-reset; frames after the episode's end are dropped).
  Works for the straight highway (`HighwayEnv`) and road networks (`NetworkEnv`, e.g.
  merge-v0, whose params carry the lanes and obstacles `render` draws).
- `render_frames`: frames of an already stacked state trajectory (any leading axes).
- `write_video`: frames to a .gif (Pillow) or .mp4 (imageio-ffmpeg) file through imageio,
  imported only there.
- `rollout_gif`: both, in one call (what the training scripts use for `rollout.gif`).

Frame rate: highway-env's `metadata["render_fps"]`, 2 x policy_frequency frames per second
for one frame per env step, 2 x simulation_frequency with `every_frame=True` (as with its
video recorder registered). highway-env's env exposes no per-frame states, and neither
does `HighwayEnv.step_env`; `every_frame=True` replays each env step frame by frame on a
copy of the env whose policy period is one simulation frame (`frame_env`): the action on
the first frame, IDLE (a no-op on the targets) after it, as highway-env's `_simulate`
applies it. The env step itself (the state the episode goes on from) is always the
ordinary `step_env`, and the last frame of each step is drawn from it.
"""

import dataclasses
import functools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import IDLE
from jaxhighway.env import Env
from jaxhighway.network_env import NetworkEnv
from jaxhighway.render import make_camera, render
from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.utils import compiler_options

Policy = Callable[[Array, Array], Array]
"""`policy(key, obs) -> action` (shape `env.action_shape`), traceable."""

VIDEO_REAL_TIME_RATIO = 2  # envs/common/abstract.py::AbstractEnv.update_metadata


def video_fps(env: Env, every_frame: bool = False) -> float:
    """highway-env's `render_fps`: 2 x policy_frequency, or 2 x simulation_frequency when
    every simulation frame is rendered."""
    c = env.env_config
    return float(VIDEO_REAL_TIME_RATIO * (c.simulation_frequency if every_frame
                                          else c.policy_frequency))  # fmt: skip


def frame_env(env: Env) -> Env:
    """A copy of `env` whose `step_env` advances one simulation frame (policy_frequency =
    simulation_frequency); its time and rewards are meaningless, its vehicles are not."""
    c = env.env_config
    fine = dataclasses.replace(c, policy_frequency=c.simulation_frequency)
    if isinstance(env, NetworkEnv):
        return NetworkEnv(env.scenario, fine, env.config, env.spec, checked=False,
                          bit_exact=env.bit_exact)  # fmt: skip
    return HighwayEnv(fine, env.config, checked=False)


def episode_steps(env: Env, params: Any) -> int:
    """Env steps of a full-length episode: ceil(duration * policy_frequency), or the
    scenario's step cap where there is no time limit (merge-v0: its episodes end when the
    ego crashes or passes the merge), see `Env.episode_step_bound`."""
    duration = float(params.duration)
    if not math.isfinite(duration):
        return env.episode_step_bound(params)
    return int(math.ceil(duration * env.env_config.policy_frequency - 1e-9))


def render_frames(states: Any, env: Env, params: Any = None, **render_kwargs: Any) -> Array:
    """Frames of a stacked trajectory (e.g. the states of a `lax.scan`), jitted and vmapped
    over every leading axis: uint8 (*leading, height, width, 3).

    Args:
        states: `EnvState` whose vehicle arrays have leading axes (time, envs, ...).
        env: the env.
        params: the env's params (unbatched), required for a `NetworkEnv` (see `render`).
        **render_kwargs: `agent`, `width`, `height`, `scaling`, `centering` of `render`.
    """
    make_camera(env, *(render_kwargs.get(k) for k in ("width", "height", "scaling",
                                                       "centering")))  # fmt: skip
    vehicles = getattr(states, "vehicles", states)
    lead = vehicles.speed.shape[:-1]
    flat = jax.tree.map(lambda x: x.reshape(-1, *x.shape[len(lead) :]), vehicles)
    params = params if isinstance(env, NetworkEnv) else None  # the highway's road is fixed
    frames = _render_batch(flat, params, env, tuple(sorted(render_kwargs.items())))
    return frames.reshape(*lead, *frames.shape[1:])


@functools.partial(jax.jit, static_argnums=(2, 3))
def _render_batch(vehicles, params, env, kwargs):
    return jax.vmap(lambda v: render(v, env, params=params, **dict(kwargs)))(vehicles)


def rollout_frames(
    env: Env,
    params: Any,
    policy: Policy,
    key: Array,
    *,
    num_steps: int | None = None,
    every_frame: bool = False,
    **render_kwargs: Any,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Run one episode of `policy` from `env.reset_env(key_reset)` and render it.

    The rollout and the rendering are one jitted scan (compiled per call); the episode
    stops at its end (`info["done"]`) or after `num_steps`.

    Args:
        env, params: the env (a `HighwayEnv` or a `NetworkEnv`) and its params.
        policy: `policy(key, obs) -> action`.
        key: PRNG key (reset and policy keys are split from it).
        num_steps: env steps to run at most (default: a full episode,
            `episode_steps`).
        every_frame: render every simulation frame (n_frames per env step) instead of one
            frame per env step.
        **render_kwargs: `agent`, `width`, `height`, `scaling`, `centering` of `render`.

    Returns:
        (frames, info): frames uint8 (T, height, width, 3) on the host, the initial state
        first; info has "steps" (env steps run), "return" (agent 0, or per agent),
        "crashed" (at the end, per controlled vehicle), "fps" (`video_fps`).
    """
    if num_steps is None:
        num_steps = episode_steps(env, params)
    if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"num_steps must be a positive int, got {num_steps!r}")
    make_camera(env, *(render_kwargs.get(k) for k in ("width", "height", "scaling",
                                                       "centering")))  # fmt: skip
    kwargs = tuple(sorted(render_kwargs.items()))
    out = _jitted_rollout()(env, params, policy, key, num_steps, every_frame, kwargs)
    frame0, frames, valid, ret, crashed = jax.device_get(out)
    steps = int(valid.sum())
    per_step = frames.shape[1]
    frames = np.concatenate([frame0[None], frames[:steps].reshape(-1, *frames.shape[2:])])
    info = {
        "steps": steps,
        "frames": len(frames),
        "frames_per_step": per_step,
        "return": ret.tolist(),
        "crashed": crashed.tolist(),
        "fps": video_fps(env, every_frame),
    }
    return frames, info


@functools.cache
def _jitted_rollout():
    # Built on first use: `compiler_options()` initialises the backend.
    return jax.jit(_rollout, static_argnums=(0, 2, 4, 5, 6), compiler_options=compiler_options())


def _rollout(env, params, policy, key, num_steps, every_frame, kwargs):
    kwargs = dict(kwargs)
    c = env.env_config
    fine = frame_env(env) if every_frame else None
    per_step = c.n_frames if every_frame else 1
    key_reset, key_run = jax.random.split(key)
    obs, state = env.reset_env(key_reset, params)
    frame0 = render(state, env, params=params, **kwargs)

    def step(carry, key):
        obs, state, running, ret = carry
        key_act, key_step = jax.random.split(key)
        action = policy(key_act, obs)
        obs, new_state, reward, _, _, info = env.step_env(key_step, state, action, params)
        frames = render(new_state, env, params=params, **kwargs)[None]
        if every_frame and per_step > 1:

            def frame(s, i):
                # The action on the first frame, then IDLE (action id 1 in every space).
                a = jnp.where(i == 0, jnp.asarray(action, jnp.int32), IDLE)
                _, s, *_ = fine.step_env(key_step, s, a, params)
                return s, render(s, env, params=params, **kwargs)

            _, sub = jax.lax.scan(frame, state, jnp.arange(per_step - 1))
            frames = jnp.concatenate([sub, frames])
        ret = ret + jnp.where(running, reward, 0.0)
        return (obs, new_state, running & ~info["done"], ret), (frames, running)

    reward_shape = (env.num_agents,) if env.multi_agent else ()
    carry = (obs, state, jnp.asarray(True), jnp.zeros(reward_shape))
    carry, (frames, valid) = jax.lax.scan(step, carry, jax.random.split(key_run, num_steps))
    _, state, _, ret = carry
    crashed = state.vehicles.crashed[jnp.asarray(env.controlled)]
    return frame0, frames, valid, ret, crashed  # frames: (num_steps, per_step, H, W, 3)


def write_video(path: str | Path, frames: Any, fps: float) -> Path:
    """Write uint8 frames (T, H, W, 3) to `path`: .gif (looping, via Pillow) or .mp4 (H.264
    via imageio-ffmpeg; odd sizes are padded by one pixel). Needs `imageio` (and
    `imageio-ffmpeg` for .mp4)."""
    import imageio.v3 as iio

    path = Path(path)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or not len(frames):
        raise ValueError(f"frames must be uint8 (T, H, W, 3) with T >= 1, got "
                         f"{frames.dtype} {frames.shape}")  # fmt: skip
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        # GIF delays are whole centiseconds.
        duration = max(round(100 / fps), 1) * 10
        iio.imwrite(path, frames, extension=".gif", duration=duration, loop=0)
    elif suffix == ".mp4":
        h, w = frames.shape[1:3]
        frames = np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        iio.imwrite(path, frames, extension=".mp4", plugin="FFMPEG", fps=fps,
                    macro_block_size=1)  # fmt: skip
    else:
        raise ValueError(f"path must end in .gif or .mp4, got {str(path)!r}")
    return path


def rollout_gif(
    env: Env,
    params: Any,
    policy: Policy,
    key: Array,
    path: str | Path,
    *,
    every_frame: bool = False,
    fps: float | None = None,
    num_steps: int | None = None,
    **render_kwargs: Any,
) -> dict[str, Any]:
    """Roll out one episode of `policy`, render it and write it to `path` (.gif or .mp4).

    Args:
        env, params, policy, key, num_steps, every_frame, **render_kwargs: as in
            `rollout_frames`.
        path: output file.
        fps: frames per second (default: highway-env's, `video_fps`).

    Returns:
        `rollout_frames`' info, plus "path" and "seconds" (video length).
    """
    frames, info = rollout_frames(
        env, params, policy, key, num_steps=num_steps, every_frame=every_frame, **render_kwargs
    )
    fps = info["fps"] if fps is None else fps
    info["path"] = str(write_video(path, frames, fps))
    info["fps"], info["seconds"] = fps, len(frames) / fps
    return info
