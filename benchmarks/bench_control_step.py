"""One LVSPC control step on the CPU: ensemble on one image + GP-UKF + MPPI with the GP's uncertainty.

    ./dev python benchmarks/bench_control_step.py [--steps 15] [--threads 1 2] [--write]

K = 1000 samples, T = 40 steps, 200 inducing points (the paper's values), the cart-pole model on a real
tethered-mass camera frame and the `tether/cartpole` task cost, the `quick` and `paper` ensemble sizes (random
weights: latency does not depend on training). The MPPI variance path is timed four ways in one run: the
cached exact posterior on the outputs the cost reads (the default), the same on every output, its low-rank
factor, and gpytorch's own predictive variance. The GP is
fitted briefly on simulated cart-pole episodes so that every cache is the real one.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402

from lvspc_core.config import PRESETS, FilterConfig, GPConfig, MPPIConfig, PerceptionConfig  # noqa: E402
from lvspc_core.control.mppi import MPPI  # noqa: E402
from lvspc_core.filtering.gpukf import GPUKF  # noqa: E402
from lvspc_core.learning.gp import TransitionGP  # noqa: E402
from lvspc_core.perception.ensemble import Architecture, Ensemble, Normaliser, make_members  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.specs import sigma_entries_of  # noqa: E402
from lvspc_core.symbolic import SymbolicDynamics  # noqa: E402
from lvspc_core.trajectory import Trajectory  # noqa: E402


class GpytorchVariance:
    """The same GP, but MPPI's variance goes through gpytorch's predictive distribution."""

    def __init__(self, gp: TransitionGP) -> None:
        self.gp = gp

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.gp.mean_correction(z, u)

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        var = self.gp.gpytorch_variance(z, u)  # gpytorch predicts every output in one batched call
        return var if outputs is None else var[:, list(outputs)]


class EveryOutputVariance(GpytorchVariance):
    """The cached exact path computing all n outputs whatever the cost reads (the step before sigma_entries)."""

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        var = self.gp.variance_exact(z, u)
        return var if outputs is None else var[:, list(outputs)]


class LowRankVariance(GpytorchVariance):
    def __init__(self, gp: TransitionGP, rank: int) -> None:
        super().__init__(gp)
        self.rank = rank

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        return self.gp.variance_lowrank(z, u, self.rank, outputs)


def simulated_episodes(model, dyn, count: int, steps: int, seed: int) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    z0, actions = model.sample_rollout_inputs(rng, count, steps)
    rho = torch.as_tensor(model.nominal_parameters)
    states = dyn.rollout(torch.as_tensor(z0), torch.as_tensor(actions), rho).numpy()[:, :steps]
    m = model.observation_dim
    out = []
    for i in range(count):
        sigma = 0.01 + 0.05 * rng.random((steps, m))
        mu = states[i, :, :m] + sigma * rng.standard_normal((steps, m))
        out.append(Trajectory(mu, sigma**2, actions[i]))
    return out


def ensemble_for(preset: str, model, image_spec) -> Ensemble:
    cfg = PerceptionConfig(**PRESETS[preset].get("perception", {}))
    arch = Architecture.build(cfg, image_spec, model.observation_dim)
    members = make_members(arch, seed=0)
    norm = Normaliser(np.zeros(model.observation_dim), np.ones(model.observation_dim))
    return Ensemble(members, norm, image_spec, model.state_names[: model.observation_dim], torch.device("cpu"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=15, help="control steps timed per configuration")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--gpytorch-steps", type=int, default=3, help="steps timed on gpytorch's (slow) path")
    parser.add_argument("--write", action="store_true", help="record the result in docs/performance.md")
    args = parser.parse_args()

    load = os.getloadavg()[0]
    registry = load_plugins(strict=True)
    pairing = registry.pairing("cartpole", "tether")
    model = pairing.model
    dyn = SymbolicDynamics.from_model(model)
    dtype = torch.float32
    rho = torch.as_tensor(model.nominal_parameters, dtype=dtype)

    def dynamics(z, u):
        return dyn(z, u, rho)

    env = pairing.env.factory()
    obs, info = env.reset(seed=0, options={"task": env.test_tasks()[0]})
    frames = [obs]
    for _ in range(30):
        obs, *_ = env.step(np.array([0.6]))
        frames.append(obs)
    env.close()
    cost = pairing.cost.factory(info["task"], torch.device("cpu"), dtype)

    gp_cfg = GPConfig(inducing_points=200, iterations=30)
    gp = TransitionGP.create(model.state_dim, model.control_dim, gp_cfg, free_mean=False, device="cpu", dtype=dtype)
    gen = torch.Generator().manual_seed(0)
    tick = time.perf_counter()
    gp.fit(simulated_episodes(model, dyn, 20, 60, 0), dynamics, FilterConfig(), model.unobserved_initial_std, gen)
    fit_s = time.perf_counter() - tick

    y_seen = torch.tensor([0.2, 0.4, -0.9], dtype=dtype)
    var_seen = torch.full((model.observation_dim,), 1e-4, dtype=dtype)
    entries = sigma_entries_of(cost, model.state_dim)
    read = f"{len(entries)} of {model.state_dim}" if entries else f"all {model.state_dim}"
    variance_paths = {
        f"exact cached, the cost's σ entries ({read}; default)": gp,
        f"exact cached, all {model.state_dim} outputs": EveryOutputVariance(gp),
        "low-rank r=32": LowRankVariance(gp, 32),
        "gpytorch predictive": GpytorchVariance(gp),
    }
    mppi_cfg = MPPIConfig(samples=1000, horizon=40, temperature=pairing.cost.temperature)
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for preset in ("quick", "paper"):
            ensemble = ensemble_for(preset, model, pairing.renderer.image_spec)
            for label, transition in variance_paths.items():
                if preset == "paper" and transition is not gp:
                    continue
                ukf = GPUKF(dynamics, model.observation_dim, FilterConfig(), transition, state_dim=model.state_dim)
                mppi = MPPI(dynamics, model.control_lower, model.control_upper, mppi_cfg, torch.Generator().manual_seed(1), "cpu", dtype, transition)
                mppi.reset()
                parts: dict[str, list[float]] = {"ensemble": [], "gpukf": [], "mppi": [], "total": []}
                belief, u = None, None
                steps = args.gpytorch_steps if label.startswith("gpytorch") else args.steps
                for t in range(steps + 1):
                    image = torch.as_tensor(frames[t % len(frames)]).unsqueeze(0)
                    t0 = time.perf_counter()
                    ensemble.predict(image)  # untrained weights: timed, but the filter gets a plausible y
                    mu, var = y_seen, var_seen
                    t1 = time.perf_counter()
                    belief = ukf.initial_belief(mu, var, 1.0) if belief is None else ukf.step(belief, u, mu, var)
                    t2 = time.perf_counter()
                    u = mppi.command(belief.mean, cost, beta=2.0)
                    t3 = time.perf_counter()
                    if t == 0:
                        continue  # warm-up
                    for key, value in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t3 - t0)):
                        parts[key].append(value)
                med = {k: 1e3 * statistics.median(v) for k, v in parts.items()}
                rows.append((threads, preset, label, med))
                print(threads, preset, label, {k: round(v, 1) for k, v in med.items()}, flush=True)

    best = min(r[3]["total"] for r in rows if r[2].startswith("exact cached, the cost's"))
    slow = [r[3]["total"] for r in rows if r[2].startswith("gpytorch")]
    lines = [
        "One control step of the online loop: the ensemble on one 64×64 image, one GP-UKF predict+update with the "
        "GP's Q, and one MPPI command (K = 1000, T = 40, cart-pole dynamics, `tether/cartpole` cost, GP variance "
        f"at all 40,000 rollout points, 200 inducing points, float32; the cost reads σ at {read} state entries, "
        "and the default path computes only those outputs). Median over the timed steps, in ms. "
        f"The GP was fitted for 30 Adam steps on 20 simulated episodes first ({fit_s:.1f} s).",
        "",
        "| torch threads | ensemble size | MPPI variance path | ensemble | GP-UKF | MPPI | total |",
        "|---|---|---|---|---|---|---|",
    ]
    for threads, preset, label, med in rows:
        lines.append(
            f"| {threads} | {preset} | {label} | {med['ensemble']:.1f} | {med['gpukf']:.1f} | {med['mppi']:.1f} | {med['total']:.1f} |"
        )
    lines.append("")
    totals = {(t, p, label.split(" (")[0]): med["total"] for t, p, label, med in rows}
    for threads in args.threads:
        entries, every = totals.get((threads, "quick", "exact cached, the cost's σ entries")), totals.get(
            (threads, "quick", f"exact cached, all {model.state_dim} outputs")
        )
        if entries and every:
            lines.append(
                f"{threads} thread(s), quick: computing only the cost's σ entries takes {entries:.1f} ms per step "
                f"against {every:.1f} ms for all outputs ({every / entries:.2f}×)."
            )
    if slow:
        lines.append(f"Best exact-path step: {best:.1f} ms; gpytorch's path: {min(slow):.0f} ms ({min(slow) / best:.1f}× slower).")
    publish("Control step (ensemble + GP-UKF + MPPI)", lines, "performance.md", load, args.write)


if __name__ == "__main__":
    main()
