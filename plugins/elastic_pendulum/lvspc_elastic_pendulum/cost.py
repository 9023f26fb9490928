"""The tether task's costs for elastic-pendulum trajectories ``z [..., T, 6]``: the cart-pole's, re-read.

Both costs are lvspc-tether's, unchanged in every term (:mod:`lvspc_tether.cost`); they read positions only,
which the two models share (``z[..., :3]``). What differs is the state's length and where the designed cost's
``slack`` term comes from: the cart-pole names slack from the tension its rigid pole would need; the elastic
pendulum's spring says it directly, slack while the pivot-to-mass distance is below the rest length.
"""

from __future__ import annotations

import torch
from lvspc_tether.cost import POSITION_ENTRIES, CartpoleTetherCost, PaperTetherCost

from lvspc_elastic_pendulum.dynamics import REST_LENGTH, STATE_NAMES

#: POSITION_ENTRIES is the cart-pole cost's: both states start with cart x, mass x, mass y.
__all__ = ["POSITION_ENTRIES", "ElasticPaperTetherCost", "ElasticTetherCost"]


class ElasticTetherCost(CartpoleTetherCost):
    """The designed tether cost (``elastic_pendulum``, the default) with the spring's own slack test."""

    state_dim = len(STATE_NAMES)

    def slack(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the tether is slack, the mass nearer the pivot than the rest length."""
        cart, mass = self._positions(z)
        return torch.hypot(mass[..., 0] - cart[..., 0], mass[..., 1] - cart[..., 1]) < REST_LENGTH


class ElasticPaperTetherCost(PaperTetherCost):
    """The paper's tether cost (``elastic_pendulum_paper``) on elastic-pendulum states (it has no slack term)."""

    state_dim = len(STATE_NAMES)
