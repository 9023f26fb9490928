"""Which DeepMind Control Suite tasks lvspc registers, at which image sizes, with CURL's action repeat.

The values the literature fixed live here once: DMC's 1,000-step episodes, the 84×84 frames CURL (and
SAC+AE, DrQ, ...) train on beside lvspc's own 64×64, and the action repeat of CURL's per-task table (its
Table 5: cartpole 8; finger 2, walker 2; cheetah, reacher, ball_in_cup 4), which the baselines' ``dmc``
preset takes for cartpole.
"""

from __future__ import annotations

from dataclasses import dataclass

from lvspc_core.specs import ImageSpec

#: DMC's episode: 1,000 control steps (10 s of cartpole at its 0.01 s control timestep); its return is the
#: sum of the per-step rewards in [0, 1] over them, so at most 1,000.
EPISODE_STEPS = 1000
#: The sizes lvspc registers: 64 (lvspc's CNN size, the bare env name), 84 (the literature's, name suffix
#: ``_84``) and 100 (``_100``: what CURL renders, to crop 84×84 windows from).
IMAGE_SIZES: tuple[int, ...] = (64, 84, 100)
#: CURL's action repeat per DMC domain (CURL paper, Table 5).
CURL_ACTION_REPEAT: dict[str, int] = {
    "cartpole": 8,
    "finger": 2,
    "walker": 2,
    "cheetah": 4,
    "reacher": 4,
    "ball_in_cup": 4,
}
#: The fixed test tasks: the seed of the DMC task's random state, which draws each episode's initial state.
#: CURL evaluates on 10 episodes; training episodes draw their seeds at or above TEST_SEEDS_END.
TEST_SEEDS: tuple[int, ...] = tuple(range(10))
TEST_SEEDS_END = 1_000


@dataclass(frozen=True)
class DmcTask:
    """One suite task, by its dm_control domain and task names."""

    domain: str
    task: str
    description: str
    control_dim: int = 1

    @property
    def name(self) -> str:
        return f"dmc_{self.domain}_{self.task}"

    @property
    def action_repeat(self) -> int:
        return CURL_ACTION_REPEAT[self.domain]


TASKS: tuple[DmcTask, ...] = (
    DmcTask("cartpole", "swingup", "swing the pole up from hanging and balance it, cart centred"),
    DmcTask("cartpole", "balance", "keep the pole upright from near upright, cart centred"),
)


def image_spec(size: int) -> ImageSpec:
    """RGB frames of ``size``×``size``, as dm_control renders them."""
    return ImageSpec(height=size, width=size, streams=(3,), stream_names=("rgb",))


def env_name(task: DmcTask, size: int) -> str:
    """``dmc_cartpole_swingup`` at 64×64, ``dmc_cartpole_swingup_84`` at 84×84, and so on."""
    return task.name if size == IMAGE_SIZES[0] else f"{task.name}_{size}"
