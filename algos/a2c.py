"""A2C (synchronous advantage actor-critic) as a setting of the PPO learner, for single-
and multi-agent jaxhighway, with a Gaussian policy for ContinuousAction by default.

Origin: Mnih et al. 2016, "Asynchronous Methods for Deep Reinforcement Learning" (its
synchronous variant), with Stable-Baselines3's A2C defaults (5-step rollouts, RMSprop,
gamma 0.99, no advantage normalisation, no entropy bonus, 64 x 64 tanh networks, one
state-independent log std starting at 0).

Why a setting of `algos.ippo` and not a second learner: with one epoch of one minibatch
the PPO update takes a single gradient step at the rollout's own parameters, where the
probability ratio is exactly 1 and the clipped value prediction equals the prediction,
so the clipped surrogate's gradient is the policy gradient `-A * grad log pi(a|s)` and
the value loss's is `(V - target) * grad V`: A2C's loss, term for term. Everything else
(truncation bootstrap from the true next observation, masks of terminated agents, data
parallelism over devices, evaluation and checkpoints) is IPPO's.
"""

import dataclasses
import sys
from typing import Literal

from algos import ippo
from algos.ippo import (  # noqa: F401  (the algorithm API)
    ActorCritic,
    critic_input,
    env_config,
    greedy_action,
    init_inputs,
    make_env,
    make_network,
)

NAME = "a2c"


@dataclasses.dataclass(frozen=True)
class Config(ippo.Config):
    """A2C on highway: K controlled vehicles share one actor-critic (1: single-agent)."""

    action: Literal["DiscreteMetaAction", "DiscreteAction", "ContinuousAction"] = "ContinuousAction"
    """Each agent's action type (default ContinuousAction: a Gaussian policy)."""
    num_steps: int = 5
    """Rollout length per env per update (SB3's n_steps)."""
    update_epochs: int = 1
    """Must be 1: one gradient step per rollout (A2C)."""
    num_minibatches: int = 1
    """Must be 1: the whole rollout is the batch (A2C)."""
    lr: float = 7e-4
    """RMSprop learning rate."""
    anneal_lr: bool = False
    """Linearly anneal the learning rate to 0 (SB3: constant)."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 1.0
    """1: n-step returns bootstrapped from the rollout's last value (A2C)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor and of the critic MLPs."""
    optimizer: Literal["adam", "rmsprop"] = "rmsprop"
    """RMSprop (decay 0.99, eps 1e-5), as SB3's A2C."""
    normalize_advantages: bool = False
    """SB3's A2C does not normalise advantages."""

    def __post_init__(self):
        for name in ("update_epochs", "num_minibatches"):
            if getattr(self, name) != 1:
                raise ValueError(
                    f"{name}={getattr(self, name)}: A2C takes one gradient step on each whole "
                    f"rollout ({name}=1); for several epochs or minibatches use PPO "
                    "(algos.ippo, examples/train_ippo.py)"
                )


# IPPO's `init`, `rollout` and `update_step` in the A2C setting; `make_train(config)(rng)`.
make_train_fns, make_train = ippo.setting_functions(__name__)

if __name__ == "__main__":
    ippo.main(sys.modules[__name__])
