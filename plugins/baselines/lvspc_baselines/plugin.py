"""lvspc hook implementations: the ``curl`` and ``planet`` baselines."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.specs import BaselineSpec

from lvspc_baselines import curl, planet


@hookimpl
def lvspc_register_baselines() -> list[BaselineSpec]:
    return [
        BaselineSpec(
            name="curl",
            factory=curl.CurlAgent,
            presets=curl.PRESETS,
            description="CURL: SAC from stacked frames with a contrastive loss on random shifts (Srinivas et al. 2020)",
        ),
        BaselineSpec(
            name="planet",
            factory=planet.PlanetAgent,
            presets=planet.PRESETS,
            description="PlaNet: RSSM world model with CEM planning in its latent space (Hafner et al. 2019)",
        ),
    ]
