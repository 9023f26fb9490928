"""lvspc-gusty: the cart-pole as its own complex system, plus a gust band the simple model does not know.

A ground-truth test of the learning half of LVSPC: perception is as good as it gets (the env is drawn by the
cart-pole renderer), ρ is the nominal one, and the only model error is a regional force, so the GP's σᶻ should
be high in the band and nowhere else (:mod:`lvspc_gusty.env`, :mod:`lvspc_gusty.dynamics`).
"""

from lvspc_gusty.env import GustyEnv
from lvspc_gusty.geometry import BAND_X, BAND_Y, GUST_FORCE

__all__ = ["BAND_X", "BAND_Y", "GUST_FORCE", "GustyEnv"]
