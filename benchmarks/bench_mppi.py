"""Our MPPI against pytorch-mppi on the same cart-pole dynamics, task cost, K, T, λ and noise, in one run.

    ./dev python -m benchmarks.bench_mppi [--commands 50] [--tasks 1] [--samples 1000] [--horizon 40] [--threads 1] [--write]

For each of the first ``--tasks`` tether test tasks, the cart-pole starts in the state the tether env resets
to (``info`` of ``env.reset``, mapped to z), and each controller runs a closed loop of ``--commands`` commands
*on the model itself* (z_{t+1} = f̂_ρ(z_t, u_t), nominal ρ): no perception, no filter, so the comparison is
MPPI against MPPI. The cost is the registered ``tether/cartpole`` TaskCost (distance with goal memory δ_g,
collision memory, off-screen; β = 0 for the comparison). pytorch-mppi's ``running_cost`` is memoryless, so the
cost is handed to it as its ``terminal_state_cost`` over the whole [K, T, n] trajectory (which it supports),
with a zero running cost. Differences that remain by design: pytorch-mppi adds MPPI's own action-perturbation
cost λ·Uᵀ Σ⁻¹ ε, draws from the global torch RNG, and does not keep the nominal plan as a sample.

Reported per controller: median and 90th-percentile wall time per command, the total task cost of the
executed closed-loop trajectory (sum over steps of the cost's terms, on the states actually visited), and the
step at which the goal was reached. A third row runs our MPPI with a GP-like variance: softplus of random RBF
features on 200 points of (z, u) (the shape of a sparse GP's variance, at its cost), evaluated once on all
K·T points per iteration, with the cost's β_max.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from benchmarks._report import parse_args, publish
from lvspc_core.config import MPPIConfig
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.control.cost import build_cost
from lvspc_core.control.mppi import MPPI
from lvspc_core.symbolic import SymbolicDynamics

DTYPE = torch.float32


def cartpole_state(info: dict) -> np.ndarray:
    """z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] of a tether env state; θ̇ from the cart-to-mass vector's rotation."""
    cart, mass = info["cart_position"], info["mass_position"]
    rel = mass - cart
    rel_v = info["mass_velocity"] - np.array([info["cart_velocity"], 0.0])
    omega = (rel[0] * rel_v[1] - rel[1] * rel_v[0]) / float(rel @ rel)
    return np.array([cart[0], mass[0], mass[1], info["cart_velocity"], omega])


class RandomFeatureVariance:
    """A GP-shaped variance: softplus(φ(z, u) W) with RBF features φ on 200 random centres; zero mean."""

    def __init__(self, n: int, k: int, points: int, seed: int) -> None:
        gen = torch.Generator().manual_seed(seed)
        scale = torch.tensor([1.5, 1.5, 1.0, 2.0, 4.0] + [1.0] * k, dtype=DTYPE)[: n + k]
        self.centres = (torch.rand(points, n + k, generator=gen, dtype=DTYPE) * 2 - 1) * scale
        self.inv_length = 1.0 / (0.5 * scale)
        self.weights = torch.randn(points, n, generator=gen, dtype=DTYPE) * 0.05
        self.n = n

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(z)

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        x = torch.cat([z, u], dim=-1) * self.inv_length
        c = self.centres * self.inv_length
        sq = (x * x).sum(-1, keepdim=True) - 2 * x @ c.T + (c * c).sum(-1)
        weights = self.weights if outputs is None else self.weights[:, list(outputs)]
        return torch.nn.functional.softplus(torch.exp(-0.5 * sq.clamp_min(0)) @ weights) * 1e-2


@dataclass
class Outcome:
    name: str
    times: list[float]
    total_cost: float
    goal_step: int | None


def closed_loop(
    name: str,
    act: Callable[[torch.Tensor], torch.Tensor],
    dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    cost,
    z0: torch.Tensor,
    commands: int,
) -> Outcome:
    """Run ``commands`` steps of ``act`` on the model; price the visited trajectory with the task cost (β = 0)."""
    z, states, actions, times = z0.clone(), [], [], []
    for _ in range(commands):
        tick = time.perf_counter()
        u = act(z)
        times.append(time.perf_counter() - tick)
        u = torch.as_tensor(u, dtype=DTYPE).reshape(-1)
        with torch.inference_mode():
            z = dynamics(z.unsqueeze(0), u.unsqueeze(0))[0]
        states.append(z.clone())
        actions.append(u.clone())
    zs = torch.stack(states).unsqueeze(0)
    us = torch.stack(actions).unsqueeze(0)
    with torch.inference_mode():
        total = float(cost(zs, torch.zeros_like(zs), us, 0.0)[0])
        reached = cost.reached(zs)[0]
    goal = int(torch.nonzero(reached)[0]) + 1 if bool(reached.any()) else None
    return Outcome(name, times, total, goal)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--commands", type=int, default=50)
    parser.add_argument("--tasks", type=int, default=1)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=40)
    args = parse_args(parser, threads=1)
    from pytorch_mppi import MPPI as PytorchMPPI

    registry = load_plugins()
    model = registry.model("cartpole")
    spec = registry.cost("tether", "cartpole")
    dyn = SymbolicDynamics.from_model(model)
    rho = torch.as_tensor(model.nominal_parameters, dtype=DTYPE)
    dynamics = lambda z, u: dyn(z, u, rho)  # noqa: E731
    cfg = MPPIConfig(samples=args.samples, horizon=args.horizon, temperature=spec.temperature)
    lower = torch.tensor(model.control_lower, dtype=DTYPE)
    upper = torch.tensor(model.control_upper, dtype=DTYPE)
    noise_std = cfg.noise_std * 0.5 * (upper - lower)
    env = registry.env("tether").factory()
    load_before = os.getloadavg()[0]
    results: list[tuple[dict, list[Outcome]]] = []
    for i, task in enumerate(env.test_tasks()[: args.tasks]):
        _, info = env.reset(seed=args.seed + i, options={"task": task})
        z0 = torch.as_tensor(cartpole_state(info), dtype=DTYPE)
        cost = build_cost(spec, task, torch.device("cpu"), DTYPE)
        outcomes = []

        ours = MPPI(dynamics, lower, upper, cfg, torch.Generator().manual_seed(args.seed), "cpu", DTYPE)
        outcomes.append(closed_loop("lvspc MPPI", lambda z: ours.command(z, cost, 0.0), dynamics, cost, z0, args.commands))

        torch.manual_seed(args.seed)
        theirs = PytorchMPPI(
            dynamics,
            lambda state, action: torch.zeros(state.shape[0], dtype=DTYPE),
            model.state_dim,
            torch.diag(noise_std**2),
            num_samples=args.samples,
            horizon=args.horizon,
            device="cpu",
            terminal_state_cost=lambda states, actions: cost(states[0], torch.zeros_like(states[0]), actions[0], 0.0),
            lambda_=cfg.temperature,
            u_min=lower,
            u_max=upper,
            u_init=torch.zeros(model.control_dim, dtype=DTYPE),
            U_init=torch.zeros(args.horizon, model.control_dim, dtype=DTYPE),
        )

        def their_command(z: torch.Tensor) -> torch.Tensor:
            with torch.inference_mode():
                return theirs.command(z)

        outcomes.append(closed_loop("pytorch-mppi 0.9.1", their_command, dynamics, cost, z0, args.commands))

        variance = RandomFeatureVariance(model.state_dim, model.control_dim, 200, args.seed)
        with_gp = MPPI(
            dynamics, lower, upper, cfg, torch.Generator().manual_seed(args.seed), "cpu", DTYPE, transition=variance
        )
        outcomes.append(
            closed_loop(
                f"lvspc MPPI + GP-like variance (β = {spec.beta_max:g})",
                lambda z: with_gp.command(z, cost, spec.beta_max),
                dynamics,
                cost,
                z0,
                args.commands,
            )
        )
        results.append((task, outcomes))
        for o in outcomes:
            print(
                f"task {i} {o.name:45s} median {1e3 * statistics.median(o.times):7.1f} ms/command, "
                f"total cost {o.total_cost:8.2f}, goal at step {o.goal_step}"
            )
    env.close()

    lines = [
        f"Closed loop of {args.commands} commands on the cart-pole model itself (nominal ρ, float32, CPU), "
        f"K = {args.samples}, T = {args.horizon}, λ = {cfg.temperature}, noise std = {cfg.noise_std} × half-range, "
        "one MPPI iteration per command, the registered `tether/cartpole` cost (β = 0 unless stated), start state "
        "from the tether env's reset for each test task. Total cost: the task cost of the executed trajectory "
        "(with δ_g nothing accrues once the goal is reached, so it is the cost of getting there).",
        "",
        "| task | controller | median ms/command | p90 ms/command | total cost | goal reached at step |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for i, (task, outcomes) in enumerate(results):
        for o in outcomes:
            p90 = float(np.percentile(o.times, 90)) * 1e3
            lines.append(
                f"| {i} (goal {task['goal']}) | {o.name} | {1e3 * statistics.median(o.times):.1f} | {p90:.1f} | "
                f"{o.total_cost:.2f} | {o.goal_step if o.goal_step is not None else 'not reached'} |"
            )
    publish("MPPI", lines, "performance.md", load_before, args.write)


if __name__ == "__main__":
    main()
