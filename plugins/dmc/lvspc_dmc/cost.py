"""The task cost of DMC's cart-pole tasks for the ``cartpole`` simple model: swing the mass to the top and keep
it there, cart centred.

DMC rewards an upright pole, a centred cart, small controls and a slow pole (``cartpole._get_reward``); MPPI
minimises its smooth counterpart on the model's states: ``(1 - cos angle) / 2`` (0 upright, 1 hanging) and
``0.1 x_cart²`` at every step, and the paper's goal term, the mass's distance to the top of its circle,
switched off by δ_g once a trajectory has reached the top (the other two terms keep it there). The core adds
δ_g, β·‖σᶻ‖ over the positions the CNN observes and the sum (:mod:`lvspc_core.control.cost`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from lvspc_cartpole import RAIL_Y
from lvspc_core.contracts.specs import TaskTerms

#: The mass counts as swung up within this distance of the top of its circle (about 11° for a 1 m pole).
TOP_TOLERANCE = 0.2
#: Weight of the cart's squared distance from the rail's centre, per m².
CENTRE_WEIGHT = 0.1
#: DMC's pole length (m), the goal state's.
POLE_LENGTH = 1.0
#: The state entries whose σᶻ the uncertainty term prices: the positions the CNN observes (cart x, mass x, y).
POSITION_ENTRIES = (0, 1, 2)


class UprightCost:
    """The task terms δ_g·|p_mass − top| (gated), (1 − cos angle)/2 and 0.1·x_cart² (every step)."""

    def __init__(self, task: Mapping[str, Any], device: torch.device, dtype: torch.dtype) -> None:
        self.device, self.dtype = device, dtype

    @staticmethod
    def _pole(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Cart-to-mass vector (dx, dy) and its length."""
        dx, dy = z[..., 1] - z[..., 0], z[..., 2] - RAIL_Y
        return dx, dy, torch.sqrt(dx**2 + dy**2 + 1e-12)

    def _to_top(self, z: torch.Tensor) -> torch.Tensor:
        dx, dy, length = self._pole(z)
        return torch.sqrt(dx**2 + (length - dy) ** 2 + 1e-12)

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        return self._to_top(z) < TOP_TOLERANCE

    def goal_state(self) -> torch.Tensor:
        return torch.tensor([0.0, 0.0, RAIL_Y + POLE_LENGTH, 0.0, 0.0], device=self.device, dtype=self.dtype)

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        _, dy, length = self._pole(z)
        return TaskTerms(
            gated={"goal": self._to_top(z)},
            ungated={"upright": 0.5 * (1.0 - dy / length), "centre": CENTRE_WEIGHT * z[..., 0] ** 2},
        )
