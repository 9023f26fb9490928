"""lvspc hook implementations: the ``tether``, ``tether_heavy`` and ``tether_runon`` envs (current and previous
version each) and two task costs for ``cartpole`` on each version: ``cartpole`` (designed, the default) and
``cartpole_paper`` (the paper's)."""

from __future__ import annotations

from typing import Any

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import EnvSpec, LazyFactory, TaskCostSpec

from lvspc_tether import geometry as g
from lvspc_tether.cost import POSITION_ENTRIES, CartpoleTetherCost, PaperTetherCost

#: (name, factory, description, version) of each env: one rig, camera and task, three variants. ``tether`` is
#: version 2 (lvspc-tether 0.2.0-0.4.0 changed its task cost, making v1; 0.7.0 halved the MuJoCo timestep, which
#: changes every trajectory of the chaotic chain, making v2); the other two got their v1 with the timestep.
#: Factories are named by strings, so registering the envs does not import MuJoCo.
ENVS: tuple[tuple[str, str, str, int], ...] = (
    (
        "tether",
        "lvspc_tether.env:TetherEnv",
        "MuJoCo tethered mass: a 1 m chain of 10 links with a 0.5 kg mass, swung by a slider "
        "(u in [-1, 1] -> 20 N); bring the mass into a random target without the tether touching it",
        2,
    ),
    (
        "tether_heavy",
        "lvspc_tether.heavy:HeavyTetherEnv",
        "the tether task with a 1 kg mass on a 2 kg slider (twice the cart-pole's nominal rho)",
        1,
    ),
    (
        "tether_runon",
        "lvspc_tether.env:RunOnTetherEnv",
        "the tether task with the paper's episodes: they end only at the goal or the time limit; "
        "a touch costs 10 per step and is no failure",
        1,
    ),
)
#: The version before each env's current one: MuJoCo at TIMESTEP_V1, which can diverge under violent swings.
#: Registered so that runs made with it resume and reproduce on its physics (``--env tether-v1``).
PREVIOUS_VERSION_NOTE = f" [previous version: {g.TIMESTEP_V1 * 1e3:g} ms MuJoCo timestep, can diverge; kept for its runs]"
#: The designed cart-pole task cost's description per env (the same cost on all three: same tasks, geometry,
#: units).
COST_DESCRIPTIONS = {
    "tether": "designed: delta_g*(dist(mass, goal) + OffScreen + 10*pole-within-0.1m-of-target (memory) + slack "
    "+ end_stop) + beta*||sigma_pos||; adds terms the paper's cost does not have",
    "tether_heavy": "the designed tether/cartpole cost, unchanged (same tasks, geometry and units)",
    "tether_runon": "the designed tether/cartpole cost, unchanged (its touch memory keeps plans clear of the target)",
}
PAPER_COST = "cartpole_paper"
PAPER_COST_DESCRIPTION = "the paper's: delta_g*dist(mass, goal) + OffScreen + 10*pole-touches-target (per step) + beta*||sigma||"


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name=name,
            camera=g.CAMERA,
            image_spec=g.IMAGE_SPEC,
            control_dim=1,
            max_steps=g.MAX_STEPS,
            factory=LazyFactory(factory) if current else LazyFactory(factory, {"timestep": g.TIMESTEP_V1}),
            description=description if current else description + PREVIOUS_VERSION_NOTE,
            version=version if current else version - 1,
        )
        for name, factory, description, version in ENVS
        for current in (True, False)
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    """Both costs for every registered version of each env (a cost is filed under its env's versioned id)."""
    costs = []
    for env, _factory, _description, version in ENVS:
        for env_version in (version, version - 1):
            common: dict[str, Any] = {
                "env": env, "env_version": env_version, "model": "cartpole", "temperature": g.MPPI_TEMPERATURE
            }
            costs += [
                TaskCostSpec(
                    **common,
                    factory=CartpoleTetherCost.from_task,
                    beta_max=g.BETA_MAX,
                    sigma_entries=POSITION_ENTRIES,
                    description=COST_DESCRIPTIONS[env],
                ),
                TaskCostSpec(
                    **common,
                    name=PAPER_COST,
                    factory=PaperTetherCost.from_task,
                    beta_max=g.BETA_MAX,
                    description=PAPER_COST_DESCRIPTION,
                ),
            ]
    return costs
