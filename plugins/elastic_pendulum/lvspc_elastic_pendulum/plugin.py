"""Registers the elastic-pendulum model, its front-camera renderer and its tether costs through the lvspc hooks.

The renderer is the cart-pole's (:class:`lvspc_cartpole.CartPoleRenderer`): it draws cart, tether and mass
from the positions ``z[:3]`` alone, which both models share, straight or bent as a slack tether.
"""

from __future__ import annotations

from lvspc_cartpole import FRONT_CAMERA, FRONT_VIEW, CartPoleRenderer
from lvspc_core import hookimpl
from lvspc_core.contracts.specs import RendererSpec, SimpleModel, TaskCostSpec
from lvspc_tether import geometry
from lvspc_tether import plugin as tether

from lvspc_elastic_pendulum.cost import POSITION_ENTRIES, ElasticPaperTetherCost, ElasticTetherCost
from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL

PAPER_COST = "elastic_pendulum_paper"


@hookimpl
def lvspc_register_models() -> list[SimpleModel]:
    return [ELASTIC_PENDULUM_MODEL]


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    return [
        RendererSpec(
            name="elastic_pendulum_front",
            model=ELASTIC_PENDULUM_MODEL.name,
            camera=FRONT_CAMERA,
            image_spec=FRONT_VIEW.image_spec,
            factory=CartPoleRenderer,
            description=(
                "the cart-pole's 64x64 grayscale SDF rasteriser of the tether env's front view, drawing cart, "
                "tether (straight or bent) and mass from z[:3]"
            ),
        )
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    """Both costs for every registered version of each tether env, as lvspc-tether registers the cart-pole's,
    with the cart-pole's MPPI temperature and β_max."""
    costs = []
    for env, _factory, _description, version in tether.ENVS:
        for env_version in (version, version - 1):
            common = {
                "env": env,
                "env_version": env_version,
                "model": ELASTIC_PENDULUM_MODEL.name,
                "temperature": geometry.MPPI_TEMPERATURE,
                "beta_max": geometry.BETA_MAX,
            }
            costs += [
                TaskCostSpec(
                    **common,
                    factory=ElasticTetherCost.from_task,
                    sigma_entries=POSITION_ENTRIES,
                    description="the designed tether cost (as tether/cartpole), slack where the spring is "
                    "shorter than its rest length",
                ),
                TaskCostSpec(
                    **common,
                    name=PAPER_COST,
                    factory=ElasticPaperTetherCost.from_task,
                    description=tether.PAPER_COST_DESCRIPTION,
                ),
            ]
    return costs
