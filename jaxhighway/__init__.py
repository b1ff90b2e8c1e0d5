"""jaxhighway: highway-env's highway driving as pure JAX functions."""

from jaxhighway.env import HighwayEnv
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.registration import make
from jaxhighway.types import EnvState, Vehicles

__version__ = "0.1.0"

__all__ = ["EnvConfig", "EnvParams", "EnvState", "HighwayEnv", "Vehicles", "make", "__version__"]
