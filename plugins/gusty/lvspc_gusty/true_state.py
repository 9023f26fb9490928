"""True-state MPPI on an env's test tasks: what the controller does when perception and learning are perfect.

The controller is the runner's MPPI (K = 1000, T = 40, the registered cost and λ) on the env's *true*
cart-pole state, with the simple model at a given ρ and, optionally, a stand-in for the GP: a transition
model whose mean correction is zero (as the ``full`` variant's) and whose one-step σ on the position entries
is ``sigma`` inside the gust band and 0 outside. So it separates what the env asks for from what learning
delivers:

* ``nominal``: nominal ρ, no σ (``no-gp`` with perfect perception and a sysid that keeps ρ);
* ``oracle``: σ = the gust's own one-step position error (:func:`gust_step_error`, what a perfect zero-mean
  GP would learn), priced at β (``--beta``, default the cost's β_max): ``full`` at its best;
* ``avoid``: σ = 1 m per entry in the band, a band the planner all but refuses to enter: is there a path
  around it?
* ``rho``: no σ, the simple model at ``--rho`` (e.g. the true-equivalent ρ of ``tether_heavy``).

    ./dev python -m lvspc_gusty.true_state --env cartpole_gusty --controllers nominal,oracle,avoid
    ./dev python -m lvspc_gusty.true_state --env tether_heavy --controllers nominal,rho --rho 2.06,1.04,0
    ./dev python -m lvspc_gusty.true_state --calm --controllers nominal     # the same tasks without the gust
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from lvspc_core.config import MPPIConfig
from lvspc_core.contracts.protocol import evaluation_seed
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.control.cost import build_cost
from lvspc_core.control.mppi import MPPI
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_gusty import dynamics

#: σ per position entry of the ``avoid`` controller (m).
AVOID_SIGMA = 1.0
POSITIONS = 3


class BandSigma:
    """A stand-in transition model: zero mean, σ on the position entries inside the band, 0 elsewhere."""

    def __init__(self, sigma_norm: float) -> None:
        # spread over the position entries so that the cost's ‖σ_pos‖ is sigma_norm
        self.per_entry = sigma_norm / np.sqrt(POSITIONS)

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(z)

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        inside = torch.as_tensor(dynamics.in_band(z[:, 1].cpu().numpy(), z[:, 2].cpu().numpy()), dtype=z.dtype)
        columns = len(outputs) if outputs is not None else z.shape[-1]
        var = (self.per_entry**2) * inside[:, None].expand(-1, columns).clone()
        if outputs is None:
            var[:, POSITIONS:] = 0.0
        return var.to(z.device)


def gust_step_error(count: int = 400, seed: int = 0) -> float:
    """Median ‖one-step position error‖ the gust causes over swinging states with the mass in the band."""
    from lvspc_cartpole.sampling import states_from_angles

    rng = np.random.default_rng(seed)
    errors = []
    while len(errors) < count:
        z = states_from_angles(
            np.array(rng.uniform(-0.9, 0.5)), np.array(rng.uniform(-0.7, 0.7)), np.array(1.0),
            np.array(rng.uniform(-1.5, 1.5)), np.array(rng.uniform(-3.0, 3.0)),
        )
        if not dynamics.in_band(z[1], z[2]):
            continue
        u = float(rng.uniform(-1.0, 1.0))
        gust, calm = z.copy(), z.copy()
        for _ in range(dynamics.SUBSTEPS):
            gust, calm = dynamics.substep(gust, u), dynamics.substep(calm, u, force=0.0)
        errors.append(np.linalg.norm((gust - calm)[:POSITIONS]))
    return float(np.median(errors))


def cartpole_state(info: Mapping[str, Any]) -> np.ndarray:
    """z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] from an env's positions and velocities (tether or gusty)."""
    cart, mass = np.asarray(info["cart_position"]), np.asarray(info["mass_position"])
    rel = mass - cart
    rel_v = np.asarray(info["mass_velocity"]) - np.array([info["cart_velocity"], 0.0])
    omega = (rel[0] * rel_v[1] - rel[1] * rel_v[0]) / float(rel @ rel)
    return np.array([cart[0], mass[0], mass[1], info["cart_velocity"], omega])


def run_tasks(
    env_name: str, rho: np.ndarray, sigma: float, beta: float, seed: int, calm: bool = False
) -> list[dict[str, Any]]:
    """One episode per test task (the runner's evaluation reset seeds); outcome, steps and in-gust steps.
    ``calm``: ``cartpole_gusty`` without its gust (the same tasks, for reference)."""
    registry = load_plugins()
    model = registry.model("cartpole")
    spec = registry.cost(env_name, "cartpole")
    env = registry.env(env_name).factory(gust_force=0.0) if calm else registry.env(env_name).factory()
    dyn = SymbolicDynamics.from_model(model)
    rho_t = torch.as_tensor(rho, dtype=torch.float32)
    transition = BandSigma(sigma) if sigma > 0 else None
    rows = []
    try:
        for i, task in enumerate(env.test_tasks()):
            mppi = MPPI(
                lambda z, u: dyn(z, u, rho_t), model.control_lower, model.control_upper,
                MPPIConfig(temperature=spec.temperature), torch.Generator().manual_seed(seed * 1000 + i),
                "cpu", torch.float32, transition=transition,
            )
            cost = build_cost(spec, task, torch.device("cpu"), torch.float32)
            _, info = env.reset(seed=evaluation_seed(i), options={"task": task})
            gusts = 0
            for t in range(env.max_steps):
                state = torch.as_tensor(cartpole_state(info), dtype=torch.float32)
                u = mppi.command(state, cost, beta if transition is not None else 0.0).numpy()
                _, _, terminated, truncated, info = env.step(u.astype(np.float64))
                gusts += int(info["events"].get("in_gust", False))
                if terminated or truncated:
                    break
            outcome = "goal" if info["goal_reached"] else (info["failure_reason"] or "time limit")
            rows.append({"task": i, "outcome": outcome, "steps": t + 1, "in_gust_steps": gusts})
    finally:
        env.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="cartpole_gusty")
    p.add_argument("--controllers", default="nominal,oracle,avoid", help="nominal, oracle, avoid, rho")
    p.add_argument("--beta", type=float, default=None, help="β of oracle/avoid (default: the cost's β_max)")
    p.add_argument("--rho", default=None, help="ρ of the 'rho' controller, comma-separated")
    p.add_argument("--seeds", default="0", help="MPPI seeds, comma-separated")
    p.add_argument("--calm", action="store_true", help="cartpole_gusty without the gust (reference)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    registry = load_plugins()
    nominal = registry.model("cartpole").nominal_parameters
    beta = args.beta if args.beta is not None else registry.cost(args.env, "cartpole").beta_max
    settings = {
        "nominal": (nominal, 0.0),
        "oracle": (nominal, gust_step_error() if "oracle" in args.controllers else 0.0),
        "avoid": (nominal, AVOID_SIGMA * np.sqrt(POSITIONS)),
        "rho": (np.array([float(v) for v in args.rho.split(",")]) if args.rho else nominal, 0.0),
    }
    for name in args.controllers.split(","):
        rho, sigma = settings[name]
        for seed in (int(s) for s in args.seeds.split(",")):
            start = time.perf_counter()
            rows = run_tasks(args.env, rho, sigma, beta, seed, args.calm)
            wins = sum(r["outcome"] == "goal" for r in rows)
            gusts = sum(r["in_gust_steps"] for r in rows)
            fails = sorted({r["outcome"] for r in rows} - {"goal"})
            steps = [r["steps"] for r in rows if r["outcome"] == "goal"]
            span = f" in {min(steps)}–{max(steps)} steps (median {np.median(steps):g})" if steps else ""
            print(
                f"{args.env}{' (calm)' if args.calm else ''} {name} (rho={np.round(rho, 3).tolist()}, sigma={sigma:.3g}, beta={beta:g}) seed {seed}: "
                f"{wins}/{len(rows)} reached{span}, {gusts} in-gust steps, failures {fails}, "
                f"{time.perf_counter() - start:.0f} s",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
