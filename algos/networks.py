"""The learners' networks: an MLP with orthogonal init and the actor-critic of IPPO, MAPPO
and A2C (PureJaxRL's layout: separate actor and critic MLPs), with a categorical head for
discrete actions or a diagonal Gaussian for ContinuousAction; DQN's Q-network (an MLP,
optionally after two convolutions)."""

from collections.abc import Sequence

import distrax
import flax.linen as nn
import jax.numpy as jnp
import numpy as np
from flax.linen.initializers import constant, orthogonal


class MLP(nn.Module):
    """Hidden layers with orthogonal(sqrt 2) init, then a linear head."""

    hidden_sizes: Sequence[int]
    out_dim: int
    out_scale: float
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x):
        act = nn.tanh if self.activation == "tanh" else nn.relu
        for width in self.hidden_sizes:
            x = nn.Dense(width, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(x)
            x = act(x)
        return nn.Dense(
            self.out_dim, kernel_init=orthogonal(self.out_scale), bias_init=constant(0.0)
        )(x)


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs on flattened inputs: the actor on the observation
    (its last `obs_ndim` axes: 2 for Kinematics, 3 for TimeToCollision), the critic on
    the same observation (IPPO) or on its own input (its last `critic_ndim` axes; MAPPO's
    global state, `algos.mappo`).

    `continuous`: the policy is a diagonal Gaussian over `action_dim` unbounded numbers
    (the env clips ContinuousAction's commands to [-1, 1]), with a state-independent
    log standard deviation starting at `log_std_init` (PureJaxRL's continuous PPO, SB3's
    A2C/PPO); otherwise a categorical over `action_dim` actions."""

    action_dim: int
    hidden_sizes: Sequence[int] = (128, 128)
    activation: str = "tanh"
    obs_ndim: int = 2
    critic_ndim: int | None = None  # None: the critic reads the observation
    continuous: bool = False
    log_std_init: float = 0.0

    def setup(self):
        self.actor = MLP(self.hidden_sizes, self.action_dim, 0.01, self.activation)
        self.critic = MLP(self.hidden_sizes, 1, 1.0, self.activation)
        if self.continuous:
            self.log_std = self.param("log_std", constant(self.log_std_init), (self.action_dim,))

    def __call__(self, x, critic_x=None):
        critic_x = x if critic_x is None else critic_x
        return self.policy(x), self.value(critic_x)

    def policy(self, x):
        """Actor only, (..., *observation shape) -> Categorical over (...) actions, or a
        diagonal Gaussian over (..., action_dim) commands."""
        x = x.reshape((*x.shape[: x.ndim - self.obs_ndim], -1))
        out = self.actor(x)
        if self.continuous:
            scale = jnp.broadcast_to(jnp.exp(self.log_std), out.shape)
            return distrax.MultivariateNormalDiag(loc=out, scale_diag=scale)
        return distrax.Categorical(logits=out)

    def value(self, x):
        """Critic only, (..., *critic input shape) -> (...)."""
        ndim = self.obs_ndim if self.critic_ndim is None else self.critic_ndim
        return self.critic(x.reshape((*x.shape[: x.ndim - ndim], -1)))[..., 0]


class QNetwork(nn.Module):
    """MLP on the flattened observation (its last `obs_ndim` axes) -> one Q-value per
    action, after convolutions over the observation's last two axes (its first, of
    three, the channels) with `torso` "cnn" (two 3 x 3: small grids) or "nature_cnn"
    (the Nature DQN's 8 x 8 / 4, 4 x 4 / 2, 3 x 3 / 1: frames, SB3's CnnPolicy). uint8
    observations (images) are scaled to [0, 1] first, as SB3 does."""

    action_dim: int
    hidden_sizes: Sequence[int] = (256, 256)
    obs_ndim: int = 2
    torso: str = "mlp"

    @nn.compact
    def __call__(self, x):
        batch = x.shape[: x.ndim - self.obs_ndim]
        if x.dtype == jnp.uint8:
            x = x.astype(jnp.float32) / 255.0
        if self.torso != "mlp":
            x = jnp.moveaxis(x.reshape((-1, *x.shape[x.ndim - 3 :])), 1, -1)  # NHWC
            if self.torso == "nature_cnn":
                layers = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
                for features, size, stride in layers:
                    x = nn.relu(nn.Conv(features, (size, size), (stride, stride), "VALID")(x))
            else:
                x = nn.relu(nn.Conv(32, (3, 3), padding="SAME")(x))
                x = nn.relu(nn.Conv(64, (3, 3), strides=(2, 2), padding="SAME")(x))
            x = x.reshape((*batch, -1))
        else:
            x = x.reshape((*batch, -1))
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.action_dim)(x)
