"""lvspc hook implementations: each DMC task of :data:`lvspc_dmc.suite.TASKS` at each of its image sizes."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.specs import EnvSpec, LazyFactory

from lvspc_dmc.suite import EPISODE_STEPS, IMAGE_SIZES, TASKS, env_name, image_spec


@hookimpl
def lvspc_register_envs() -> list[EnvSpec]:
    return [
        EnvSpec(
            name=env_name(task, size),
            camera=f"dmc_{task.domain}/camera0",
            image_spec=image_spec(size),
            control_dim=task.control_dim,
            max_steps=EPISODE_STEPS,
            # a string, so listing plugins does not import dm_control
            factory=LazyFactory("lvspc_dmc.env:DmcEnv", {"domain": task.domain, "task": task.task, "size": size}),
            description=(
                f"DeepMind Control {task.domain}/{task.task} ({task.description}), {size}x{size} RGB from dm_control, "
                f"1,000-step episodes, reward in [0, 1] per step (return = DMC's); CURL's action repeat {task.action_repeat}"
            ),
        )
        for task in TASKS
        for size in IMAGE_SIZES
    ]
