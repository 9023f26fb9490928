"""lvspc hook implementations: the ``cartpole_gusty`` env and its ``cartpole_gusty/cartpole`` task cost."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import EnvSpec, TaskCostSpec
from lvspc_tether import geometry as tether

from lvspc_gusty import geometry as g
from lvspc_gusty.cost import gusty_cost
from lvspc_gusty.env import GustyEnv


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name="cartpole_gusty",
            camera=g.CAMERA,
            image_spec=g.IMAGE_SPEC,
            control_dim=1,
            max_steps=g.MAX_STEPS,
            factory=GustyEnv,
            description=(
                f"the cartpole model itself at nominal rho, drawn by cartpole_front, plus a {g.GUST_FORCE:g} N "
                f"gust on the mass in x {list(g.BAND_X)} x y {list(g.BAND_Y)}; hit the tether task's target"
            ),
        )
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    return [
        TaskCostSpec(
            env="cartpole_gusty",
            model="cartpole",
            factory=gusty_cost,
            beta_max=tether.BETA_MAX,
            temperature=tether.MPPI_TEMPERATURE,
            description="the tether/cartpole cost with collision margin 0 and no slack term (a rigid pole), and beta*||sigma|| over the whole state",
        )
    ]
