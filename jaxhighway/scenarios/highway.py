"""highway-v0 and highway-fast-v0 (highway_env/envs/highway_env.py): the straight road,
simulated on its fast path (`HighwayEnv`: x-sorted neighbour index and collision broad
phase, closed-form lane geometry)."""

from jaxhighway.config import highway_defaults, validate_highway


class HighwayScenario:
    name = "highway"
    ids = ("highway-v0", "highway-fast-v0")

    def default_config(self, env_id: str) -> dict:
        return highway_defaults(env_id)

    def validate(self, cfg: dict) -> None:
        validate_highway(cfg)

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.env import HighwayEnv
        from jaxhighway.params import build

        env_config, params = build(env_id, cfg)
        return HighwayEnv(env_config, cfg, checked=checked, bit_exact=bit_exact), params


HIGHWAY = HighwayScenario()
