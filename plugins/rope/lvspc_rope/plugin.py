"""The lvspc hooks of lvspc-rope: the rope env in its registered settings (:data:`ENVS`) and their task cost
for the ``rigid_link`` model (plugin lvspc-rigid-link, whose camera names the env's views).

The env is named as ``"lvspc_rope.env:RopeEnv"`` with each setting's arguments, so registering it imports no
PyBullet: the env module is imported when an env is first built.
"""

from __future__ import annotations

from dataclasses import dataclass

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import EnvSpec, ImageSpec, LazyFactory, TaskCostSpec
from lvspc_rigid_link.camera import camera_name
from lvspc_rope import geometry
from lvspc_rope.cost import BETA_MAX, MPPI_TEMPERATURE, PAPER_BETA_MAX, PaperRopeCost, RopeRigidLinkCost


@dataclass(frozen=True)
class RopeSetting:
    """What a registered rope env changes from the task: the image size, whether the camera sees the arms,
    and the goal."""

    resolution: int = 64
    arms: bool = True
    goal: tuple[float, float, float] = geometry.GOAL
    goal_radius: float = geometry.GOAL_RADIUS

    def describe(self) -> str:
        text = f"two KUKA iiwa arms moving a rope into a narrow gap (PyBullet), RGBD {self.resolution}x{self.resolution}"
        if not self.arms:
            text += ", the arms hidden from the camera"
        if (self.goal, self.goal_radius) != (geometry.GOAL, geometry.GOAL_RADIUS):
            goal = ", ".join(f"{v:g}" for v in self.goal)
            text += f", the goal at ({goal}) m, radius {self.goal_radius:g} m"
        return text


#: env name → setting. ``rope`` is the task; ``rope128`` the paper's image size (64×64 renders ~1.5× faster);
#: ``rope_armless`` hides the arms, so the grippers must be read from the rope and a snag that bends it could
#: bias y; ``rope_armless_deep`` also moves the goal below the protrusions, so the rope must pass them.
ENVS: dict[str, RopeSetting] = {
    "rope": RopeSetting(),
    "rope128": RopeSetting(resolution=128),
    "rope_armless": RopeSetting(arms=False),
    "rope_armless_deep": RopeSetting(arms=False, goal=geometry.DEEP_GOAL, goal_radius=geometry.DEEP_GOAL_RADIUS),
}
MODEL = "rigid_link"
PAPER_COST = "rigid_link_paper"


def _env_spec(name: str, setting: RopeSetting) -> EnvSpec:
    return EnvSpec(
        name=name,
        camera=camera_name(setting.resolution, setting.arms),
        image_spec=ImageSpec(setting.resolution, setting.resolution, streams=(3, 1), stream_names=("rgb", "depth")),
        control_dim=6,
        max_steps=geometry.MAX_STEPS,
        factory=LazyFactory(
            "lvspc_rope.env:RopeEnv",
            {"resolution": setting.resolution, "show_arms": setting.arms, "goal": setting.goal, "goal_radius": setting.goal_radius},
        ),
        description=setting.describe(),
    )


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [_env_spec(name, setting) for name, setting in ENVS.items()]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    """Per env: the designed cost (``rigid_link``, the default) and the paper's (``rigid_link_paper``)."""
    costs = []
    for name in ENVS:
        costs += [
            TaskCostSpec(
                env=name,
                model=MODEL,
                factory=RopeRigidLinkCost,
                beta_max=BETA_MAX,
                temperature=MPPI_TEMPERATURE,
                description="designed: grid distance of the link centre to the gap (δ_g, not in the paper) + β‖σᶻ‖ "
                "(β 30) + 100·link collision",
            ),
            TaskCostSpec(
                env=name,
                model=MODEL,
                name=PAPER_COST,
                factory=PaperRopeCost,
                beta_max=PAPER_BETA_MAX,
                temperature=MPPI_TEMPERATURE,
                description="the paper's: grid distance of the link centre to the gap + β‖σᶻ‖ (β 1000) + 100·link collision",
            ),
        ]
    return costs
