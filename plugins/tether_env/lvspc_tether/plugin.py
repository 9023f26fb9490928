"""lvspc hook implementations: the ``tether``, ``tether_heavy`` and ``tether_runon`` envs and their task costs for
``cartpole``."""

from __future__ import annotations

from typing import Any

from lvspc_core import hookimpl
from lvspc_core.specs import EnvSpec, TaskCostSpec

from lvspc_tether import geometry as g
from lvspc_tether.costs import CartpoleTetherCost

#: ``tether`` is version 1: lvspc-tether 0.2.0-0.4.0 changed its task cost (the collision margin, the slack
#: and end-stop terms), so results from before are not those of this task. Its env is named by a string, so
#: registering it does not import MuJoCo.
TETHER_VERSION = 1

#: (name, factory, description, extra EnvSpec fields) of each env: one rig, camera and task, three variants.
ENVS: tuple[tuple[str, str, str, dict[str, Any]], ...] = (
    (
        "tether",
        "lvspc_tether.env:TetherEnv",
        "MuJoCo tethered mass: a 1 m chain of 10 links with a 0.5 kg mass, swung by a slider "
        "(u in [-1, 1] -> 20 N); bring the mass into a random target without the tether touching it",
        {"version": TETHER_VERSION},
    ),
    (
        "tether_heavy",
        "lvspc_tether.heavy:HeavyTetherEnv",
        "the tether task with a 1 kg mass on a 2 kg slider (twice the cart-pole's nominal rho)",
        {},
    ),
    (
        "tether_runon",
        "lvspc_tether.env:RunOnTetherEnv",
        "the tether task with the paper's episodes: they end only at the goal or the time limit; "
        "a touch costs 10 per step and is no failure",
        {},
    ),
)
#: The cart-pole task cost's description per env (the same cost on all three: same tasks, geometry, units).
COST_DESCRIPTIONS = {
    "tether": "delta_g*dist(mass, goal) + OffScreen + 10*pole-touched-target (memory) + beta*||sigma_pos||",
    "tether_heavy": "the tether/cartpole cost, unchanged (same tasks, geometry and units)",
    "tether_runon": "the tether/cartpole cost, unchanged (its touch memory keeps plans clear of the target)",
}


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name=name,
            camera=g.CAMERA,
            image_spec=g.IMAGE_SPEC,
            control_dim=1,
            max_steps=g.MAX_STEPS,
            factory=factory,
            description=description,
            **extra,
        )
        for name, factory, description, extra in ENVS
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    return [
        TaskCostSpec(
            env=env,
            model="cartpole",
            factory=CartpoleTetherCost.from_task,
            beta_max=g.BETA_MAX,
            temperature=g.MPPI_TEMPERATURE,
            description=description,
        )
        for env, description in COST_DESCRIPTIONS.items()
    ]
