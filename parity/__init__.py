"""Parity tooling against highway-env 1.12.1 (imports highway_env; jaxhighway never does)."""

from parity.state_translate import from_highway_env, state_from_highway_env

__all__ = ["from_highway_env", "state_from_highway_env"]
