"""What each LVSPC variant learns, as data: one :class:`Variant` per named preset, so a new variant is a line.

The paper compares the full method with two ablations (its Fig. 3): no GP (system identification only) and a
GP with a free mean. ``nominal`` is the paper's "naive simple model" (nominal ρ, nothing learned), so that the
contribution of system identification (``no-gp`` − ``nominal``) and of the GP (``full`` − ``no-gp``) are
separate numbers. ``gp-filter-only`` and ``gp-cost-only`` place the full variant's GP in one of the two places
that use it, to tell which one a result comes from.

This module is a leaf: it imports nothing of lvspc, so the configuration can validate names against it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

GPMean = Literal["none", "zero", "free"]


@dataclass(frozen=True)
class Variant:
    """Which parts of Algorithm 1's learning run after each episode, and where the learned GP is used.

    ``identify_parameters``: fit ρ by system identification (else ρ stays nominal).
    ``gp``: no GP, the paper's zero-mean PPGP (only Q(z, u) is learned), or a GP whose mean μ_f is learned too.
    ``gp_in_filter``: the GP-UKF predicts with the GP (μ_f and Q); ``gp_in_control``: MPPI's rollouts do (μ_f,
    and σᶻ for the cost's β·σᶻ term).
    """

    name: str
    description: str
    identify_parameters: bool = True
    gp: GPMean = "zero"
    gp_in_filter: bool = True
    gp_in_control: bool = True

    @property
    def learns_gp(self) -> bool:
        return self.gp != "none"

    @property
    def free_mean(self) -> bool:
        return self.gp == "free"


_ALL = (
    Variant("full", "system identification and the zero-mean GP, in the filter and in MPPI (the paper's method)"),
    Variant("no-gp", "system identification only: the simple model with the fitted ρ", gp="none"),
    Variant("gp-mean", "system identification and a GP with a learned mean μ_f", gp="free"),
    Variant("nominal", "nothing learned: the simple model at its nominal ρ", identify_parameters=False, gp="none"),
    Variant("gp-filter-only", "full, with the GP in the filter only (MPPI neither sees μ_f nor prices σᶻ)", gp_in_control=False),
    Variant("gp-cost-only", "full, with the GP in MPPI only (the filter predicts with the simple model)", gp_in_filter=False),
)

#: Every variant by name, in the order reports list them.
VARIANTS: Mapping[str, Variant] = {v.name: v for v in _ALL}

#: The names, as the configuration's ``Literal`` type.
VARIANT_NAMES: tuple[str, ...] = tuple(VARIANTS)

#: The paper's three variants: what ``lvspc sweep`` runs unless told otherwise.
DEFAULT_SWEEP: tuple[str, ...] = ("full", "no-gp", "gp-mean")
