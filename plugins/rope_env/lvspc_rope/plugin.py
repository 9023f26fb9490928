"""The lvspc hooks of lvspc-rope: the rope env (64×64 as ``rope``, 128×128 as ``rope128``, 64×64 with the
arms hidden from the camera as ``rope_armless``) and its task cost for the ``rigid_link`` model (which lives
in the lvspc-rigid-link plugin; nothing here imports it)."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.specs import EnvSpec, ImageSpec, TaskCostSpec
from lvspc_rope.camera import Camera
from lvspc_rope.cost import BETA_MAX, MPPI_TEMPERATURE, RopeRigidLinkCost
from lvspc_rope.env import MAX_STEPS, RopeEnv

#: env name → (image resolution, arms seen by the camera); the 128×128 one is the paper's, 64×64 renders
#: ~1.5× faster. Without the arms the grippers must be read from the rope, so a snag that bends it biases y.
VIEWS: dict[str, tuple[int, bool]] = {"rope": (64, True), "rope128": (128, True), "rope_armless": (64, False)}
ARMLESS = "-armless"  # camera-name suffix of the views without the arms (lvspc_rigid_link.camera.ARMLESS)
MODEL = "rigid_link"


def _env_spec(name: str, resolution: int, arms: bool) -> EnvSpec:
    return EnvSpec(
        name=name,
        camera=Camera(resolution, resolution).name + ("" if arms else ARMLESS),
        image_spec=ImageSpec(resolution, resolution, streams=(3, 1), stream_names=("rgb", "depth")),
        control_dim=6,
        max_steps=MAX_STEPS,
        factory=lambda: RopeEnv(resolution, show_arms=arms),
        description=f"two KUKA iiwa arms moving a rope into a narrow gap (PyBullet), RGBD {resolution}x{resolution}"
        + ("" if arms else ", the arms hidden from the camera"),
    )


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [_env_spec(name, res, arms) for name, (res, arms) in VIEWS.items()]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    return [
        TaskCostSpec(
            env=name,
            model=MODEL,
            factory=RopeRigidLinkCost,
            beta_max=BETA_MAX,
            temperature=MPPI_TEMPERATURE,
            description="grid distance of the link centre to the gap (δ_g) + β‖σᶻ‖ + 100·link collision",
        )
        for name in VIEWS
    ]
