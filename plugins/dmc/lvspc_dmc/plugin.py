"""lvspc hook implementations: each DMC task of :data:`lvspc_dmc.suite.TASKS` in each of its
:data:`~lvspc_dmc.suite.VARIANTS`, and for lvspc's variant of the cart-pole tasks the ``cartpole`` model's
renderer (dm_control's own scene) and task cost."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import EnvSpec, LazyFactory, RendererSpec, TaskCostSpec

from lvspc_dmc.cost import POSITION_ENTRIES
from lvspc_dmc.suite import EPISODE_STEPS, TASKS, VARIANTS, image_spec

#: lvspc's variant of each cart-pole task (the bare name, at the cart-pole model's period): the envs with a cost.
CARTPOLE_ENVS = tuple(t.name for t in TASKS if t.domain == "cartpole")


def camera(domain: str) -> str:
    return f"dmc_{domain}/camera0"


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name=task.name + variant.suffix,
            camera=camera(task.domain),
            image_spec=image_spec(variant.size),
            control_dim=task.control_dim,
            max_steps=EPISODE_STEPS // variant.control_steps,
            # a string, so listing plugins does not import dm_control
            factory=LazyFactory(
                "lvspc_dmc.env:DmcEnv",
                {"domain": task.domain, "task": task.task, "size": variant.size, "control_steps": variant.control_steps},
            ),
            description=(
                f"DeepMind Control {task.domain}/{task.task} ({task.description}): {variant.description}; "
                f"the task's reward (return = DMC's); CURL's action repeat {task.action_repeat}"
            ),
        )
        for task in TASKS
        for variant in VARIANTS
    ]


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    """One per frame size, so that every cart-pole env has a renderer of its camera and size."""
    return [
        RendererSpec(
            "dmc_cartpole_scene" + variant.suffix,
            model="cartpole",
            camera=camera("cartpole"),
            image_spec=image_spec(variant.size),
            factory=LazyFactory("lvspc_dmc.renderer:CartpoleSceneRenderer", {"size": variant.size}),
            description=f"cartpole states in dm_control's own cart-pole scene and camera at {variant.size}x{variant.size}, materials tinted, pixel noise",
        )
        for variant in VARIANTS
    ]


@hookimpl
def lvspc_register_costs() -> list[TaskCostSpec]:
    return [
        TaskCostSpec(
            env=env,
            model="cartpole",
            factory="lvspc_dmc.cost:UprightCost",
            beta_max=1.0,
            sigma_entries=POSITION_ENTRIES,
            description="delta_g*|mass - top| + (1 - cos angle)/2 + 0.1 x_cart^2 + beta*||sigma|| of the positions",
        )
        for env in CARTPOLE_ENVS
    ]
