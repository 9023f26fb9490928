"""The lvspc hooks of lvspc-free-ends: the free-ends model, its overhead RGBD renderers (one per view of the
rope env's settings: 64², 128², 64² without the arms) and its two costs for every rope env.

The costs are the rope env's own (:mod:`lvspc_rope.cost`), which read only the two ends: the rope's centre is
their midpoint, and the collision check is the straight segment between them. That segment cannot see the
middle of a slack rope sagging onto a protrusion: the cost of this model is blind to the snags its rope can
make (the rigid link's is not, since its rope is the segment).
"""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import ImageSpec, RendererSpec, SimpleModel, TaskCostSpec
from lvspc_free_ends.model import FREE_ENDS_MODEL
from lvspc_free_ends.renderer import FreeEndsRenderer
from lvspc_rigid_link import camera
from lvspc_rope import ENVS, PaperRopeCost, RopeRigidLinkCost, cost

PAPER_COST = "free_ends_paper"
#: (resolution, arms drawn) of each renderer: one per distinct view of the rope env's settings.
VIEWS: tuple[tuple[int, bool], ...] = tuple(dict.fromkeys((s.resolution, s.arms) for s in ENVS.values()))


@hookimpl
def lvspc_register_models() -> list[SimpleModel]:
    return [FREE_ENDS_MODEL]


def _renderer_spec(resolution: int, arms: bool) -> RendererSpec:
    return RendererSpec(
        name=f"free_ends_overhead{resolution}" + ("" if arms else "_armless"),
        model=FREE_ENDS_MODEL.name,
        camera=camera.camera_name(resolution, arms),
        image_spec=ImageSpec(resolution, resolution, streams=(3, 1), stream_names=("rgb", "depth")),
        factory=lambda: FreeEndsRenderer(resolution, arms=arms),
        description=f"ray-cast RGBD {resolution}x{resolution}: a rope hanging between the ends, 1-3 randomized "
        "blocks and protrusions" + (", arm capsules" if arms else ", no arms"),
    )


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    return [_renderer_spec(r, arms) for r, arms in VIEWS]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    """Per rope env: the designed cost (``free_ends``, the default) and the paper's (``free_ends_paper``), with
    the rigid link's MPPI temperature and β_max."""
    costs = []
    for name in ENVS:
        costs += [
            TaskCostSpec(
                env=name,
                model=FREE_ENDS_MODEL.name,
                factory=RopeRigidLinkCost,
                beta_max=cost.BETA_MAX,
                temperature=cost.MPPI_TEMPERATURE,
                description="designed: grid distance of the ends' midpoint to the gap (δ_g) + β‖σᶻ‖ (β 30) + "
                "100·collision of the straight segment between the ends (blind to the sag)",
            ),
            TaskCostSpec(
                env=name,
                model=FREE_ENDS_MODEL.name,
                name=PAPER_COST,
                factory=PaperRopeCost,
                beta_max=cost.PAPER_BETA_MAX,
                temperature=cost.MPPI_TEMPERATURE,
                description="the paper's: grid distance of the ends' midpoint to the gap + β‖σᶻ‖ (β 1000) + "
                "100·collision of the straight segment between the ends (blind to the sag)",
            ),
        ]
    return costs
