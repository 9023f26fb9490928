"""lvspc hook implementations: the ``tether`` env and its ``tether/cartpole`` task cost."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.specs import EnvSpec, TaskCostSpec

from lvspc_tether import geometry as g
from lvspc_tether.costs import CartpoleTetherCost
from lvspc_tether.env import TetherEnv


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name="tether",
            camera=g.CAMERA,
            image_spec=g.IMAGE_SPEC,
            control_dim=1,
            max_steps=g.MAX_STEPS,
            factory=TetherEnv,
            description=(
                "MuJoCo tethered mass: a 1 m chain of 10 links with a 0.5 kg mass, swung by a slider "
                "(u in [-1, 1] -> 20 N); bring the mass into a random target without the tether touching it"
            ),
        )
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    return [
        TaskCostSpec(
            env="tether",
            model="cartpole",
            factory=CartpoleTetherCost.from_task,
            beta_max=g.BETA_MAX,
            temperature=g.MPPI_TEMPERATURE,
            description=(
                "delta_g*dist(mass, goal) + OffScreen + 10*pole-touched-target (memory) + beta*||sigma_pos||"
            ),
        )
    ]
