"""jaxhighway: highway-env's driving environments as pure JAX functions."""

import jaxhighway.adapters  # noqa: F401  (registers the "jaxhighway/..." Gymnasium ids)
from jaxhighway.config import multi_agent_config
from jaxhighway.custom_observation import CustomObservationEnv, with_observation
from jaxhighway.env import Env
from jaxhighway.network_env import NetworkEnv, NetworkParams
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.registration import make
from jaxhighway.render import render
from jaxhighway.scenarios import ENV_IDS
from jaxhighway.seeding import reset_from_highway_seed
from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.types import EnvState, Vehicles
from jaxhighway.utils import compiler_options

__version__ = "0.1.0"

__all__ = [
    "ENV_IDS",
    "CustomObservationEnv",
    "Env",
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "HighwayEnv",
    "NetworkEnv",
    "NetworkParams",
    "Vehicles",
    "compiler_options",
    "make",
    "multi_agent_config",
    "render",
    "reset_from_highway_seed",
    "with_observation",
    "__version__",
]
