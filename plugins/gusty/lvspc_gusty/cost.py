"""The task cost of ``cartpole_gusty``: the tether task's designed cost without its two tether-only allowances.

Still a designed cost, not the paper's: it keeps the touch memory, the ``end_stop`` term and δ_g on every term.

:class:`lvspc_tether.cost.CartpoleTetherCost` prices a pole within ``COLLISION_MARGIN`` (0.1 m) of the target
and a pole that would push its mass (``slack``), both standing for what a straight pole does not model of a
bending, folding tether. Here the true system *is* the straight pole, so both are off (margin 0, slack weight
0). With them on, true-state MPPI that steers clear of the band (the ``avoid`` controller of
docs/learning-envs.md) mostly ran out of time instead of reaching the target.

The uncertainty term (the core's) is the paper's β·‖σᶻ‖ over the whole state (the spec's ``sigma_entries`` is
None), not the tether cost's position entries: a gust
is a force, so the GP learns it as velocity noise (tests/test_gp_regional.py: σ on the velocity 4× higher in a
band, σ on the position not at all), and MPPI records one-step σ, which never carries a velocity error into the
positions. Pricing positions only would make this env unable to test the GP.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from lvspc_tether.cost import CartpoleTetherCost
from lvspc_tether.tasks import Task


def gusty_cost(task: Mapping[str, Any], device: torch.device | str, dtype: torch.dtype) -> CartpoleTetherCost:
    """The ``cartpole_gusty/cartpole`` cost of one task (its ``cart_x`` is the env's business, not the cost's)."""
    return CartpoleTetherCost(Task.from_dict(task), device, dtype, margin=0.0, slack_weight=0.0)
