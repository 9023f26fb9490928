"""System identification of ρ by maximum likelihood on high-certainty windows (paper, Sec. "System Identification").

Each episode's ``(μʸ_t, σʸ_t, u_t)`` is split into windows of ``L`` rows. Windows whose mean σʸ exceeds α are
where the CNN ensemble does not recognise the simple system in the image, so they are dropped: ρ is fitted
only where the simple model is a plausible description. For the kept windows we maximise

    log p(μʸ | ρ, z¹…zᴺ) = −Σ_i Σ_t [ ½ ‖(C ẑᵢ_t − μʸᵢ_t) / σʸᵢ_t‖² + Σ log σʸᵢ_t + (m/2) log 2π ],
    ẑᵢ_1 = zᵢ,   ẑᵢ_{t+1} = f̂(ẑᵢ_t, uᵢ_t, ρ)

over ρ (inside the model's parameter box) and every window's initial state zᵢ (single shooting).

Why CasADi + IPOPT rather than the paper's gradient ascent (Adam, lr 1e-2): the problem is a small, smooth
nonlinear least squares with a box on ρ. IPOPT on the model's own ``casadi.Function`` gets exact derivatives,
handles the box natively and converges in ~10 iterations to a tight tolerance, while Adam with a fixed
learning rate needs thousands of steps and its progress depends on the parameter scales (kilograms vs
N·m·s). On the same 24 cart-pole windows IPOPT reached ρ within 2.2% in 9 iterations; Adam at lr 1e-2, from
the same start, was still 160% off after 500 steps, with an NLL 1.3e5 above IPOPT's (``docs/performance.md``,
*System identification*).
The Hessian is the Gauss–Newton JᵀJ of the normalised residuals, assembled from per-window blocks (see
:class:`_WindowNLP`). Single shooting is enough because windows are short (L = 10–20 steps of a
non-chaotic model): it keeps one state per window as the only extra unknowns, where multiple shooting would
add L per window and as many equality constraints.

Initial states: the observed part of each zᵢ starts at μʸ, the unobserved part (velocities, say) at zero,
generically, instead of with model-specific finite differences. Then, with ρ held at ``rho_init``, the
initial states are fitted on window prefixes of growing length (3, 6, 12, …, L): a short prefix is nearly
linear in the unknown velocities, so zero is a good start there, and each longer prefix starts from the
previous answer. Started directly on full windows, a fast swing initialised at rest can settle in a wrong
basin. The fit on full windows at ``rho_init`` is the best explanation of the data the current ρ gives
(reported as ``nll_before``); the final solve frees ρ, warm-started from it.

Not in the paper: the fitted ρ replaces ``rho_init`` only if it explains the data significantly better, by
the likelihood-ratio test 2 (NLL(rho_init) − NLL(ρ̂)) ~ χ²_p at level ``cfg.significance``. After one tether
episode (2–4 windows) the maximum-likelihood ρ sat on the box's edges (pole mass 0.05 kg against 0.5) for a
gain of ~1 nat, and the next evaluation fell from 8/10 to 2/10 test tasks (docs/results/tether.md); later,
with 50–85 windows, ρ moved the NLL by < 0.05 nats: the tether data barely identify ρ at all.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import torch

from lvspc_core.config import SysIdConfig
from lvspc_core.contracts.specs import SimpleModel
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory


@dataclass(frozen=True)
class Window:
    """Rows ``start … start + L − 1`` of trajectory ``trajectory``: L observations and the L − 1 actions between."""

    trajectory: int
    start: int
    mu_y: np.ndarray  # [L, m]
    sigma_y: np.ndarray  # [L, m]
    u: np.ndarray  # [L - 1, k]

    @property
    def mean_sigma(self) -> float:
        """The window's average σʸ (over steps and observed dimensions), compared against α."""
        return float(np.mean(self.sigma_y))


@dataclass(frozen=True)
class SysIdResult:
    """What one identification did; ``rho`` is ``rho_init`` whenever ``reason`` says nothing was fitted."""

    rho: np.ndarray
    windows_used: int
    windows_dropped: int  # above the uncertainty threshold α
    nll_before: float  # negative log-likelihood of the used windows at rho_init (initial states optimised)
    nll_after: float  # … at the returned rho
    time_s: float
    rho_init: np.ndarray = field(default_factory=lambda: np.zeros(0))
    windows_total: int = 0
    windows_old: int = 0  # high-certainty windows left out because only the most recent max_windows are used
    iterations: int = 0  # IPOPT iterations of the solve with ρ free
    lr_statistic: float = float("nan")  # 2 (nll_before − NLL at the fitted ρ)
    p_value: float = float("nan")  # of lr_statistic under χ²_p: small = the fitted ρ is a real improvement
    fitted_rho: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the maximum-likelihood ρ, kept or not
    solver_status: str = ""
    success: bool = False
    reason: str = ""
    initial_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # [windows_used, n]


def likelihood_ratio_p_value(statistic: float, dof: int) -> float:
    """P(χ²_dof ≥ statistic): the regularised upper incomplete gamma Q(dof/2, statistic/2)."""
    if statistic <= 0:
        return 1.0
    half = torch.tensor([dof / 2.0, statistic / 2.0], dtype=torch.float64)
    return float(torch.special.gammaincc(half[0], half[1]))


def split_windows(trajectories: Sequence[Trajectory], length: int) -> list[Window]:
    """Consecutive windows of ``length`` rows sharing their boundary row (stride ``length − 1``).

    Sharing the boundary means every transition ``t → t + 1`` of a trajectory lies in exactly one window;
    a tail too short for a full window is left out. Windows come in chronological order.
    """
    if length < 2:
        raise ValueError(f"window length must be at least 2, got {length}")
    windows = []
    for index, traj in enumerate(trajectories):
        sigma = traj.sigma_y
        for start in range(0, len(traj) - length + 1, length - 1):
            stop = start + length
            windows.append(Window(index, start, traj.mu_y[start:stop], sigma[start:stop], traj.u[start : stop - 1]))
    return windows


def select_windows(windows: Sequence[Window], threshold: float, max_windows: int) -> tuple[list[Window], int, int]:
    """(kept, dropped for uncertainty, left out as old): windows with mean σʸ ≤ α, the most recent ``max_windows``."""
    certain = [w for w in windows if w.mean_sigma <= threshold]
    dropped = len(windows) - len(certain)
    kept = certain[-max_windows:] if len(certain) > max_windows else certain
    return kept, dropped, len(certain) - len(kept)


def _window_functions(dyn: SymbolicDynamics, length: int) -> tuple[ca.Function, ca.Function]:
    """Per window: the NLL without its constant log terms, and the blocks of its Gauss–Newton Hessian.

    Both take ``(z₁ [n], U [k, L−1], μʸ [m, L], σʸ [m, L], ρ [p])``. With the normalised residuals
    ``r = (C ẑ_t − μʸ_t)/σʸ_t`` stacked over t, the NLL is ½‖r‖² and the Gauss–Newton Hessian is JᵀJ, whose
    blocks are returned as ``(J_zᵀJ_z [n, n], J_zᵀJ_ρ [n, p], J_ρᵀJ_ρ [p, p])``.
    """
    model = dyn.model
    n, m, k, p = model.state_dim, model.observation_dim, model.control_dim, model.parameter_dim
    z1 = ca.SX.sym("z1", n)
    u = ca.SX.sym("u", k, length - 1)
    mu = ca.SX.sym("mu", m, length)
    sigma = ca.SX.sym("sigma", m, length)
    rho = ca.SX.sym("rho", p)
    z = z1
    residuals = []
    for t in range(length):
        if t > 0:
            z = dyn.function(z, u[:, t - 1], rho)
        residuals.append((z[:m] - mu[:, t]) / sigma[:, t])
    r = ca.vertcat(*residuals)
    j_z, j_rho = ca.jacobian(r, z1), ca.jacobian(r, rho)
    inputs = [z1, u, mu, sigma, rho]
    nll = ca.Function("window_nll", inputs, [0.5 * ca.sumsqr(r)])
    blocks = ca.Function("window_gn", inputs, [j_z.T @ j_z, j_z.T @ j_rho, j_rho.T @ j_rho])
    return nll, blocks


def _log_constant(windows: Sequence[Window]) -> float:
    """Σ log σʸ + ½ log 2π over every observation: the part of the NLL no decision variable changes."""
    return float(sum(np.sum(np.log(w.sigma_y)) + 0.5 * math.log(2 * math.pi) * w.sigma_y.size for w in windows))


def _prefix_lengths(length: int, first: int = 3) -> list[int]:
    """Window lengths of the continuation: 3, 6, 12, … (doubling), ending with ``length`` itself."""
    out, current = [], min(first, length)
    while current < length:
        out.append(current)
        current *= 2
    return out + [length]


class _WindowNLP:
    """The single-shooting NLP over (ρ, z¹…zᴺ) for the first ``length`` rows of each window, solved by IPOPT."""

    def __init__(self, dyn: SymbolicDynamics, windows: Sequence[Window], length: int, max_iterations: int) -> None:
        model = dyn.model
        n, p = model.state_dim, model.parameter_dim
        count = len(windows)
        self.n, self.p, self.count = n, p, count
        nll_fn, gn_fn = _window_functions(dyn, length)
        # map() lays its inputs side by side: [rows, cols · N].
        data = [
            np.concatenate([w.u[: length - 1].T for w in windows], axis=1),
            np.concatenate([w.mu_y[:length].T for w in windows], axis=1),
            np.concatenate([w.sigma_y[:length].T for w in windows], axis=1),
        ]
        rho = ca.MX.sym("rho", p)
        z1 = ca.MX.sym("z1", n, count)
        rho_rep = ca.repmat(rho, 1, count)
        objective = ca.sum2(nll_fn.map(count, "serial")(z1, *data, rho_rep))
        x = ca.veccat(rho, z1)
        # Gauss–Newton Hessian of the Lagrangian, JᵀJ, assembled from per-window blocks. CasADi's exact
        # Hessian of the mapped objective reached the same optimum in the same number of iterations but took
        # ~4x longer overall (100 windows of L = 10: 12 s vs 3 s on the shared dev machine), and L-BFGS did
        # not converge in 1000 iterations.
        zz, zr, rr = gn_fn.map(count, "serial")(z1, *data, rho_rep)
        h_zz = ca.diagcat(*ca.horzsplit(zz, n))
        h_zr = ca.vertcat(*ca.horzsplit(zr, p))
        h_rr = ca.repsum(rr, 1, count)
        lam_f = ca.MX.sym("lam_f")
        hess_lag = ca.Function(
            "nlp_hess_l",
            [x, ca.MX.sym("p", 0), lam_f, ca.MX.sym("lam_g", 0)],
            [lam_f * ca.triu(ca.blockcat([[h_rr, h_zr.T], [h_zr, h_zz]]))],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        self.objective = ca.Function("nll", [x], [objective])
        self.solver = ca.nlpsol(
            "sysid",
            "ipopt",
            {"x": x, "f": objective},
            {
                "print_time": False,
                "show_eval_warnings": False,  # IPOPT backtracks from NaN trial points by itself
                "hess_lag": hess_lag,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.max_iter": max_iterations,
                "ipopt.tol": 1e-8,
            },
        )

    def _x(self, rho: np.ndarray, states: np.ndarray) -> np.ndarray:
        return np.concatenate([rho, states.reshape(-1)])  # states [N, n] row-major = z1 [n, N] column-major

    def evaluate(self, rho: np.ndarray, states: np.ndarray) -> float:
        return float(self.objective(self._x(rho, states)))

    def solve(
        self, rho: np.ndarray, states: np.ndarray, lower: np.ndarray, upper: np.ndarray, fix_rho: bool
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """Best (states [N, n], ρ) from the given start; ρ stays at ``rho`` when ``fix_rho``."""
        free = np.full(self.n * self.count, np.inf)
        lbx = np.concatenate([rho if fix_rho else lower, -free])
        ubx = np.concatenate([rho if fix_rho else upper, free])
        out = self.solver(x0=self._x(rho, states), lbx=lbx, ubx=ubx)
        x = np.asarray(out["x"]).reshape(-1)
        return x[self.p :].reshape(self.count, self.n), np.clip(x[: self.p], lower, upper), dict(self.solver.stats())


def identify(
    model: SimpleModel,
    trajectories: list[Trajectory],
    cfg: SysIdConfig,
    rho_init: np.ndarray,
    progress: bool = False,
) -> SysIdResult:
    """Maximum-likelihood ρ (and window initial states) from episode data; see the module docstring."""
    started = time.perf_counter()
    rho0 = np.asarray(rho_init, dtype=np.float64).reshape(-1)
    p, n, m = model.parameter_dim, model.state_dim, model.observation_dim
    if rho0.shape != (p,):
        raise ValueError(f"{model.name}: rho_init must have {p} entries, got shape {np.shape(rho_init)}")
    windows = split_windows(trajectories, cfg.window)
    kept, dropped, old = select_windows(windows, cfg.uncertainty_threshold, cfg.max_windows)

    def result(reason: str, **fields: object) -> SysIdResult:
        values: dict = {
            "rho": rho0.copy(),
            "windows_used": len(kept),
            "windows_dropped": dropped,
            "nll_before": float("nan"),
            "nll_after": float("nan"),
            "rho_init": rho0.copy(),
            "windows_total": len(windows),
            "windows_old": old,
            "reason": reason,
        }
        values.update(fields)
        return SysIdResult(time_s=time.perf_counter() - started, **values)

    if p == 0:
        return result(f"model {model.name!r} has no parameters ρ: nothing to identify")
    if not kept:
        return result(
            f"no window of {cfg.window} steps with mean σʸ ≤ {cfg.uncertainty_threshold} "
            f"({len(windows)} windows, {dropped} too uncertain; α is sysid.uncertainty_threshold, in the units of y)"
        )

    lower, upper = model.parameter_bounds
    rho_start = np.clip(rho0, lower, upper)
    dyn = SymbolicDynamics.from_model(model)
    states = np.zeros((len(kept), n))
    states[:, :m] = np.stack([w.mu_y[0] for w in kept])
    # Continuation over the window length with ρ fixed: from short prefixes (nearly linear in the unknown
    # velocities, so zeros are a fine start) to the full window. Started directly on full windows, a fast
    # swing initialised at rest can settle in a wrong basin (a pole spun the wrong way round).
    for length in _prefix_lengths(cfg.window):
        nlp = _WindowNLP(dyn, kept, length, cfg.max_iterations)
        states, _, _ = nlp.solve(rho_start, states, lower, upper, fix_rho=True)
    constant = _log_constant(kept)
    nll_before = nlp.evaluate(rho_start, states) + constant
    if progress:
        print(f"[sysid] {len(kept)} windows, ρ fixed at {rho_start}: NLL {nll_before:.6g}", file=sys.stderr)
    states_hat, rho_hat, stats = nlp.solve(rho_start, states, lower, upper, fix_rho=False)
    nll_after = nlp.evaluate(rho_hat, states_hat) + constant
    status = str(stats.get("return_status", ""))
    success = bool(stats.get("success", False))
    iterations = int(stats.get("iter_count", 0))
    if progress:
        print(f"[sysid] ρ = {rho_hat} after {iterations} iterations ({status}): NLL {nll_after:.6g}", file=sys.stderr)
    solver_fields = {"iterations": iterations, "solver_status": status, "nll_before": nll_before}
    if not (np.all(np.isfinite(states_hat)) and math.isfinite(nll_after)) or nll_after > nll_before:
        return result(
            f"IPOPT did not improve on rho_init ({status}); keeping it",
            nll_after=nll_before,
            initial_states=states,
            **solver_fields,
        )
    statistic = 2.0 * (nll_before - nll_after)
    p_value = likelihood_ratio_p_value(statistic, p)
    solver_fields.update(lr_statistic=statistic, p_value=p_value, fitted_rho=rho_hat)
    if cfg.significance is not None and not p_value < cfg.significance:
        return result(
            f"the fitted ρ {np.array2string(rho_hat, precision=3)} is no significant improvement "
            f"(likelihood ratio {statistic:.3g}, p = {p_value:.2g} ≥ {cfg.significance}); keeping rho_init",
            rho=rho_start.copy(),  # rho_init inside the box: where nll_before was evaluated
            nll_after=nll_before,
            success=success,
            initial_states=states,
            **solver_fields,
        )
    return result(
        "" if success else f"IPOPT stopped with {status}; returning its best iterate",
        rho=rho_hat,
        nll_after=nll_after,
        success=success,
        initial_states=states_hat,
        **solver_fields,
    )
