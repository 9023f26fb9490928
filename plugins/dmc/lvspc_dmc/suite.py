"""Which DeepMind Control Suite tasks lvspc registers, at which image sizes, with CURL's action repeat.

The values the literature fixed live here once: DMC's 1,000-step episodes, the 84×84 frames CURL (and
SAC+AE, DrQ, ...) train on, the 100×100 CURL renders to crop them from, and the action repeat of CURL's
per-task table (cartpole 8; finger 2, walker 2; cheetah, reacher, ball_in_cup 4), which the
baselines' ``dmc`` preset takes for cartpole. Beside them, lvspc's own variant: 64×64 frames and steps of the
cart-pole simple model's 0.05 s period.
"""

from __future__ import annotations

from dataclasses import dataclass

from lvspc_core.contracts.specs import ImageSpec

#: DMC's episode: 1,000 control steps (10 s of cartpole at its 0.01 s control timestep); its return is the
#: sum of the per-step rewards in [0, 1] over them, so at most 1,000.
EPISODE_STEPS = 1000


@dataclass(frozen=True)
class Variant:
    """How one registered env shows a task: the env name's suffix, its frame size and DMC steps per step."""

    suffix: str
    size: int
    control_steps: int
    description: str


#: lvspc's variant (the bare name: 64×64, 5 DMC steps = 0.05 s per step, the cart-pole model's period) and
#: the literature's (one DMC step per step, the agent repeats actions): 84×84, and 100×100 for CURL's crops.
VARIANTS: tuple[Variant, ...] = (
    Variant("", 64, 5, "64x64 RGB, 5 DMC steps (0.05 s) per step, 200 steps"),
    Variant("_84", 84, 1, "84x84 RGB, one DMC step per step, 1,000 steps"),
    Variant("_100", 100, 1, "100x100 RGB (CURL's render, cropped to 84x84), one DMC step per step, 1,000 steps"),
)
#: CURL's action repeat per DMC domain (the CURL paper's action-repeat table; its released run.sh uses 8 on cartpole).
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


