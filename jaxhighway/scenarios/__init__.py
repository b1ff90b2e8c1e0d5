"""Scenarios: one module per highway-env environment family, looked up by env id.

Each scenario names its ids with their default configs (`ids`), validates its own keys
(`validate`) and builds its env (`build`): the highway on the straight-road fast path
(`HighwayEnv`), the others on the generic road-network env (`NetworkEnv`) with the hooks
of highway-env's `AbstractEnv` (`make_road`, `spawn`, `rewards`, `reward`, `terminated`);
a network scenario's seeded reset is its host-side NumPy draws (`seed_draws`) fed to the
same `vehicles` placement its sampled reset uses.
"""

from jaxhighway.scenarios.exit import EXIT
from jaxhighway.scenarios.highway import HIGHWAY
from jaxhighway.scenarios.merge import MERGE
from jaxhighway.scenarios.merge_generic import MERGE_GENERIC
from jaxhighway.scenarios.roundabout import ROUNDABOUT
from jaxhighway.scenarios.roundabout_generic import ROUNDABOUT_GENERIC
from jaxhighway.scenarios.two_way import TWO_WAY
from jaxhighway.scenarios.u_turn import U_TURN

SCENARIOS = (HIGHWAY, MERGE, MERGE_GENERIC, ROUNDABOUT, ROUNDABOUT_GENERIC, EXIT, TWO_WAY,
             U_TURN)  # fmt: skip
ENV_IDS = tuple(env_id for scenario in SCENARIOS for env_id in scenario.ids)


def scenario_of(env_id: str):
    """The scenario that registers `env_id`.

    Raises:
        ValueError: unknown id (the message lists the known ones).
    """
    for scenario in SCENARIOS:
        if env_id in scenario.ids:
            return scenario
    raise ValueError(f"unknown env id {env_id!r}; allowed: {list(ENV_IDS)}")
