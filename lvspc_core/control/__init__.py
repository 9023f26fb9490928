"""Model predictive control: MPPI over the simple model with an uncertainty-penalised trajectory cost."""

from lvspc_core.control.cost import PlanningCost, build_cost
from lvspc_core.control.mppi import MPPI

__all__ = ["MPPI", "PlanningCost", "build_cost"]
