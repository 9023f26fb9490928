"""lvspc hook implementations: the ``curl`` and ``planet`` baselines, and ``random``, the floor they must beat."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import BaselineSpec

from lvspc_baselines import curl, planet, random_policy


@hookimpl
def lvspc_register_baselines() -> list[BaselineSpec]:
    return [
        BaselineSpec(
            name="curl",
            factory=curl.CurlAgent,
            presets=curl.PRESETS,
            warmup_steps=curl.warmup_steps,
            description="CURL: SAC from stacked frames with a contrastive loss on random shifts (Srinivas et al. 2020)",
        ),
        BaselineSpec(
            name="planet",
            factory=planet.PlanetAgent,
            presets=planet.PRESETS,
            warmup_steps=planet.warmup_steps,
            description="PlaNet: RSSM world model with CEM planning in its latent space (Hafner et al. 2019)",
        ),
        BaselineSpec(
            name="random",
            factory=random_policy.RandomAgent,
            presets=random_policy.PRESETS,
            description="uniform random actions held for action_repeat steps (the baselines' warm-up policy); learns nothing",
        ),
    ]
