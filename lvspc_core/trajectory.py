"""What one episode leaves behind for learning: the ensemble's outputs and the actions taken.

Algorithm 2 of the paper adds ``(μʸ_t, Σʸ_t, u_t)`` to D at every step. Row ``t`` pairs the observation of
step t with the action chosen from it, so the transitions are ``(y_t, u_t) → y_{t+1}`` for ``t < T − 1``.
System identification and the GP both consume lists of these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    mu_y: np.ndarray  # [T, m] ensemble mean of y
    var_y: np.ndarray  # [T, m] ensemble variance of y (isotropic per dimension)
    u: np.ndarray  # [T, k] action chosen at step t

    def __post_init__(self) -> None:
        t = self.mu_y.shape[0]
        if self.mu_y.ndim != 2 or self.var_y.shape != self.mu_y.shape:
            raise ValueError(f"mu_y and var_y must both be [T, m], got {self.mu_y.shape} and {self.var_y.shape}")
        if self.u.ndim != 2 or self.u.shape[0] != t:
            raise ValueError(f"u must be [T, k] with T = {t}, got {self.u.shape}")
        if np.any(self.var_y <= 0):
            raise ValueError("var_y must be strictly positive")

    def __len__(self) -> int:
        return int(self.mu_y.shape[0])

    @property
    def sigma_y(self) -> np.ndarray:
        return np.sqrt(self.var_y)

    def to_dict(self) -> dict[str, list]:
        return {"mu_y": self.mu_y.tolist(), "var_y": self.var_y.tolist(), "u": self.u.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> Trajectory:
        return cls(
            np.asarray(data["mu_y"], dtype=np.float64),
            np.asarray(data["var_y"], dtype=np.float64),
            np.asarray(data["u"], dtype=np.float64),
        )
