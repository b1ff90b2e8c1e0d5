"""GrayscaleObservation: stacked grayscale frames of the top-down view, rendered on device.
Port of highway_env/envs/common/observation.py::GrayscaleObservation (highway-env 1.12.1).

Each env step renders the observer's view with `jaxhighway.render` (highway-env's look,
its own viewer config with the frame size, `scaling` and `centering_position` of the
observation), converts it to gray as highway-env does (the (height, width, 3) image moved
to x-major (width, height, 3), clip(rgb . weights, 0, 255) truncated to uint8) and pushes
it into a stack of `stack_size` frames, newest last. After a reset the stack holds zeros
and the first frame. The stack is part of the state (`GrayscaleState.frames`), so reset,
step and auto-reset stay pure functions inside the user's `jit`/`vmap`/`scan`.

    env, params = jaxhighway.make("highway-fast-v0", {"observation": {
        "type": "GrayscaleObservation", "observation_shape": [128, 64], "stack_size": 4,
        "weights": [0.2989, 0.5870, 0.1140], "scaling": 1.75}})
    obs, state = env.reset(key, params)   # (4, 128, 64) uint8
"""

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from jaxhighway.env import Env
from jaxhighway.render import render
from jaxhighway.types import EnvState
from jaxhighway.utils import float_dtype


@struct.dataclass
class GrayscaleState(EnvState):
    """An `EnvState` with the observation's frame stack.

    Attributes:
        frames: uint8 (stack_size, width, height), with an agent axis first in
            multi-agent mode (one view per controlled vehicle).
    """

    frames: Array


def to_grayscale(rgb: Array, weights: tuple[float, float, float]) -> Array:
    """highway-env's gray level of an image: (height, width, 3) uint8 -> (width, height)
    uint8, clip(r w0 + g w1 + b w2, 0, 255) truncated (computed in the default float)."""
    f = float_dtype()
    x = jnp.moveaxis(rgb, 0, 1).astype(f)
    w = [jnp.asarray(v, f) for v in weights]
    gray = x[..., 0] * w[0] + x[..., 1] * w[1] + x[..., 2] * w[2]
    return jnp.clip(gray, 0, 255).astype(jnp.uint8)


class GrayscaleEnv(Env):
    """A jaxhighway env whose observation is GrayscaleObservation's frame stack (made by
    `jaxhighway.make` for that observation type; the wrapped env's dynamics, rewards,
    termination and auto-reset are unchanged).

    Attributes:
        inner: the wrapped env (its own observation is not computed: XLA drops it).
    """

    def __init__(self, env: Env):
        config = env.env_config
        if config.grayscale is None:
            raise ValueError(f"{config.env_id}'s observation is {config.obs_type!r}, not grayscale")
        self.inner = env
        super().__init__(config, env.config, env.checked, env.bit_exact)
        self.observation_dtype = jnp.uint8

    def _key(self):
        return (type(self), self.inner._key())

    def frame(self, state: EnvState, params: Any) -> Array:
        """The newest frame of every observer, uint8 (width, height) (an agent axis first
        in multi-agent mode)."""
        g = self.env_config.grayscale

        def view(agent):
            rgb = render(state, self.inner, params=params, agent=agent, width=g.width,
                         height=g.height, scaling=g.scaling, centering=g.centering)  # fmt: skip
            return to_grayscale(rgb, g.weights)

        if not self.multi_agent:
            return view(0)
        return jax.vmap(view)(jnp.arange(self.num_agents))

    def observe(self, state: GrayscaleState, params: Any = None) -> Array:
        """The frame stack (`GrayscaleState.frames`)."""
        return state.frames

    def _with_frames(self, state: EnvState, frames: Array) -> GrayscaleState:
        return GrayscaleState(vehicles=state.vehicles, time=state.time, steps=state.steps,
                              frames=frames)  # fmt: skip

    def reset_env(self, key: Array, params: Any) -> tuple[Array, GrayscaleState]:
        _, state = self.inner.reset_env(key, params)
        return self.episode_start(state, params)

    def episode_start(self, state: EnvState, params: Any) -> tuple[Array, GrayscaleState]:
        """(obs, state) of an episode starting at the wrapped env's `state` (the stack:
        zeros and its first frame)."""
        newest = self.frame(state, params)[..., None, :, :]
        older = jnp.zeros((*newest.shape[:-3], self.env_config.grayscale.stack_size - 1,
                           *newest.shape[-2:]), jnp.uint8)  # fmt: skip
        frames = jnp.concatenate([older, newest], axis=-3)
        return frames, self._with_frames(state, frames)

    def _step_env(self, key, state, action, params, device_checks: bool):
        inner_state = EnvState(vehicles=state.vehicles, time=state.time, steps=state.steps)
        _, inner_state, reward, terminated, truncated, info = self.inner._step_env(
            key, inner_state, action, params, device_checks
        )
        newest = self.frame(inner_state, params)[..., None, :, :]
        frames = jnp.concatenate([state.frames[..., 1:, :, :], newest], axis=-3)
        return frames, self._with_frames(inner_state, frames), reward, terminated, truncated, info

    def __getattr__(self, name: str):
        # The rest of the wrapped env's API (episode_step_bound, spec, route_table, ...).
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)
