"""One LVSPC control step on the CPU: ensemble on one image + GP-UKF + MPPI with the GP's uncertainty.

    ./dev python -m benchmarks.bench_control_step [--steps 15] [--threads 1 2] [--write]

K = 1000 samples, T = 40 steps, 200 inducing points (the paper's values), the cart-pole model on a real
tethered-mass camera frame and the `tether/cartpole` task cost, the `quick` and `paper` ensemble sizes (random
weights: latency does not depend on training). The MPPI variance path is timed four ways in one run: the
cached exact posterior on the outputs the cost reads (the default), the same on every output, its low-rank
factor, and gpytorch's own predictive variance. The default path is also timed with σ evaluated on every s-th
rollout step only (``--strides``, `MPPIConfig.variance_stride`), and with the `quick` preset's GP (100
inducing points) at its stride. The GP is fitted briefly on simulated cart-pole episodes so that every cache is
the real one.

The stride is an approximation, so its error is measured too, at cart-pole states of random-action rollouts
with that GP, or (``--gp-run RUN``) at a finished run's filtered states with its learned GP: the relative
error of σ over all rollout points, the change of each sample's cost in units of λ (what MPPI's weights
exp(−S/λ) see), and the change of the command (one MPPI command from the same state and seed).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from benchmarks._report import publish
from lvspc_core.config import PRESETS, FilterConfig, GPConfig, MPPIConfig, PerceptionConfig, resolve_config
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.contracts.specs import sigma_entries_of
from lvspc_core.control.cost import build_cost
from lvspc_core.control.mppi import MPPI, variance_knots
from lvspc_core.diagnostics._load import load_run
from lvspc_core.filtering.gpukf import GPUKF
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.perception.ensemble import Architecture, Ensemble, Normaliser, make_members
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory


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


def fitted_gp(model, dynamics, episodes: list[Trajectory], inducing: int, dtype: torch.dtype) -> TransitionGP:
    gp = TransitionGP.create(
        model.state_dim, model.control_dim, GPConfig(inducing_points=inducing, iterations=30), free_mean=False, device="cpu", dtype=dtype
    )
    gp.fit(episodes, dynamics, FilterConfig(), model.unobserved_initial_std, torch.Generator().manual_seed(0))
    return gp


def simulated_states(model, dyn, count: int) -> torch.Tensor:
    """``count`` cart-pole states from random-action rollouts of the model (nominal ρ), float32."""
    rng = np.random.default_rng(1)
    rho = torch.as_tensor(model.nominal_parameters, dtype=torch.float32)
    z0, actions = model.sample_rollout_inputs(rng, count, 30)
    states = dyn.rollout(torch.as_tensor(z0, dtype=torch.float32), torch.as_tensor(actions, dtype=torch.float32), rho)
    return states[torch.arange(count), torch.as_tensor(rng.integers(0, 30, count))]


def run_gp_and_states(run: Path, model, dyn, count: int) -> tuple[TransitionGP, torch.Tensor, torch.Tensor]:
    """A finished run's GP, its ρ, and ``count`` filtered states of its data set D (simple-model GP-UKF, y = μʸ)."""
    finished = load_run(run)
    controller = finished.controller(0, ensemble=object())  # ρ and the GP only: no image is read
    if controller.gp is None:
        raise SystemExit(f"--gp-run {run}: the run has no GP (variant {finished.config.variant}); pass a `full` or `gp-mean` run")
    gp = controller.gp
    rho = torch.as_tensor(controller.rho, dtype=torch.float64)
    ukf = GPUKF(lambda z, u: dyn(z, u, rho), model.observation_dim, finished.config.filter, None, state_dim=model.state_dim)
    means = []
    with torch.no_grad():
        for traj in finished.data():
            mu, var, u = (torch.as_tensor(a, dtype=torch.float64) for a in (traj.mu_y, traj.var_y, traj.u))
            belief = ukf.initial_belief(mu[0], var[0], model.unobserved_initial_std)
            for t in range(1, len(traj)):
                belief = ukf.step(belief, u[t - 1], mu[t], var[t])
                means.append(belief.mean)
    rng = np.random.default_rng(1)
    picked = torch.stack(means)[torch.as_tensor(rng.choice(len(means), size=min(count, len(means)), replace=False))]
    return gp, rho.float(), picked.float()


def stride_accuracy(
    model, dyn, gp: TransitionGP, rho: torch.Tensor, starts: torch.Tensor, cost, mppi_cfg: MPPIConfig, strides: list[int]
) -> list[dict]:
    """Per stride: quantiles of σ's relative error, of |Δcost|/λ per sample, and of the command's change."""
    dtype = torch.float32

    def dynamics(z, u):
        return dyn(z, u, rho)

    half_range = 0.5 * (torch.as_tensor(model.control_upper) - torch.as_tensor(model.control_lower))
    entries = sigma_entries_of(cost, model.state_dim)
    cols = list(entries) if entries else list(range(model.state_dim))

    def controller(stride: int, seed: int) -> MPPI:
        cfg = mppi_cfg.model_copy(update={"variance_stride": stride})
        return MPPI(dynamics, model.control_lower, model.control_upper, cfg, torch.Generator().manual_seed(seed), "cpu", dtype, gp)

    out = []
    for stride in strides:
        sigma_err, cost_err, du = [], [], []
        for i, start in enumerate(starts):
            exact, approx = controller(1, i), controller(stride, i)
            u = torch.clamp(
                exact.warm_start() + torch.randn((1000, 40, model.control_dim), generator=torch.Generator().manual_seed(i)) * exact.noise_scale,
                exact.lower,
                exact.upper,
            )
            with torch.inference_mode():
                z, s_exact = exact.rollout(start, u, sigma_entries=entries)
                _, s_approx = approx.rollout(start, u, sigma_entries=entries)
                sigma_err.append(((s_approx - s_exact)[..., cols].abs() / s_exact[..., cols]).flatten())
                c_exact, c_approx = cost(z, s_exact, u, 2.0), cost(z, s_approx, u, 2.0)
                cost_err.append((c_approx - c_exact).abs() / mppi_cfg.temperature)
            du.append(float(((approx.command(start, cost, 2.0) - exact.command(start, cost, 2.0)).abs() / half_range).max()))
        se, ce = torch.cat(sigma_err).double(), torch.cat(cost_err).double()
        q = torch.tensor([0.5, 0.95], dtype=torch.float64)
        out.append(
            {
                "stride": stride,
                "knots": len(variance_knots(40, stride)),
                "sigma": (*torch.quantile(se, q).tolist(), float(se.max())),
                "cost": (*torch.quantile(ce, q).tolist(), float(ce.max())),
                "du": (float(np.median(du)), float(np.max(du))),
            }
        )
        print("stride", out[-1], flush=True)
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
    parser.add_argument("--strides", type=int, nargs="+", default=[1, 2, 4], help="variance strides timed and checked")
    parser.add_argument("--compiled", action="store_true", help="also time the steps with torch.compile'd dynamics")
    parser.add_argument("--gp-run", type=Path, help="measure the stride's error with this finished run's GP and states")
    parser.add_argument("--accuracy-states", type=int, default=20, help="cart-pole states for the stride's error")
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

    def fused(z, u):
        return dyn.fused(z, u, rho)

    env = pairing.env.factory()
    obs, info = env.reset(seed=0, options={"task": env.test_tasks()[0]})
    frames = [obs]
    for _ in range(30):
        obs, *_ = env.step(np.array([0.6]))
        frames.append(obs)
    env.close()
    cost = build_cost(pairing.cost, info["task"], torch.device("cpu"), dtype)

    episodes = simulated_episodes(model, dyn, 20, 60, 0)
    tick = time.perf_counter()
    gp = fitted_gp(model, dynamics, episodes, 200, dtype)
    fit_s = time.perf_counter() - tick
    quick_inducing = PRESETS["quick"]["gp"]["inducing_points"]
    quick_stride = resolve_config(preset="quick").mppi.variance_stride
    quick_gp = fitted_gp(model, dynamics, episodes, quick_inducing, dtype)

    y_seen = torch.tensor([0.2, 0.4, -0.9], dtype=dtype)
    var_seen = torch.full((model.observation_dim,), 1e-4, dtype=dtype)
    entries = sigma_entries_of(cost, model.state_dim)
    read = f"{len(entries)} of {model.state_dim}" if entries else f"all {model.state_dim}"
    default_label = f"exact cached, the cost's σ entries ({read}; default)"
    mppi_cfg = MPPIConfig(samples=1000, horizon=40, temperature=pairing.cost.temperature)
    # label → (transition model, variance stride, dynamics)
    variance_paths = {default_label: (gp, 1, dynamics)}
    variance_paths.update({f"{default_label}, stride {s}": (gp, s, dynamics) for s in args.strides if s > 1})
    quick_label = f"the `quick` preset: {quick_inducing} inducing points, stride {quick_stride}"
    variance_paths[quick_label] = (quick_gp, quick_stride, dynamics)
    if args.compiled:
        variance_paths.update(
            {f"{default_label}, stride {s}, compiled dynamics": (gp, s, fused) for s in args.strides}
        )
        variance_paths[f"{quick_label}, compiled dynamics"] = (quick_gp, quick_stride, fused)
    variance_paths.update(
        {
            f"exact cached, all {model.state_dim} outputs": (EveryOutputVariance(gp), 1, dynamics),
            "low-rank r=32": (LowRankVariance(gp, 32), 1, dynamics),
            "gpytorch predictive": (GpytorchVariance(gp), 1, dynamics),
        }
    )
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for preset in ("quick", "paper"):
            ensemble = ensemble_for(preset, model, pairing.renderer.image_spec)
            for label, (transition, stride, step_dynamics) in variance_paths.items():
                if preset == "paper" and label != default_label:
                    continue
                ukf = GPUKF(step_dynamics, model.observation_dim, FilterConfig(), transition, state_dim=model.state_dim)
                cfg = mppi_cfg.model_copy(update={"variance_stride": stride})
                mppi = MPPI(step_dynamics, model.control_lower, model.control_upper, cfg, torch.Generator().manual_seed(1), "cpu", dtype, transition)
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

    checked = [st for st in args.strides if st > 1]
    if args.gp_run is not None:
        accuracy_gp, accuracy_rho, starts = run_gp_and_states(args.gp_run, model, dyn, args.accuracy_states)
        accuracy_source = (
            f"the GP ({accuracy_gp.cfg.inducing_points} inducing points) and final ρ of `{args.gp_run}`, at "
            f"{len(starts)} states of its data set D (filtered, simple model)"
        )
    else:
        accuracy_gp, accuracy_rho = gp, rho
        starts = simulated_states(model, dyn, args.accuracy_states)
        accuracy_source = f"the same GP (200 inducing points), at {len(starts)} cart-pole states from random-action rollouts"
    accuracy = stride_accuracy(model, dyn, accuracy_gp, accuracy_rho, starts, cost, mppi_cfg, checked)
    best = min(r[3]["total"] for r in rows if r[2] == default_label)
    slow = [r[3]["total"] for r in rows if r[2].startswith("gpytorch")]
    lines = [
        "One control step of the online loop: the ensemble on one 64×64 image, one GP-UKF predict+update with the "
        "GP's Q, and one MPPI command (K = 1000, T = 40, cart-pole dynamics, `tether/cartpole` cost, GP variance "
        f"at all 40,000 rollout points, 200 inducing points, float32; the cost reads σ at {read} state entries, "
        "and the default path computes only those outputs). Median over the timed steps, in ms. "
        f"The GP was fitted for 30 Adam steps on 20 simulated episodes first ({fit_s:.1f} s). "
        "*torch threads* is torch's setting, which the ensemble, the filter and the GP variance use; MPPI's mean "
        f"rollout and cost run on `mppi.rollout_threads` = {mppi_cfg.rollout_threads}. *stride s*: σ evaluated "
        "on every s-th rollout step and the last, interpolated in between (error below); *compiled dynamics*: "
        "`compile_dynamics = true` (`SymbolicDynamics.fused`, torch.compile; compiled in the warm-up step).",
        "",
        "| torch threads | ensemble size | MPPI variance path | ensemble | GP-UKF | MPPI | total |",
        "|---|---|---|---|---|---|---|",
    ]
    for threads, preset, label, med in rows:
        lines.append(
            f"| {threads} | {preset} | {label} | {med['ensemble']:.1f} | {med['gpukf']:.1f} | {med['mppi']:.1f} | {med['total']:.1f} |"
        )
    lines.append("")
    totals = {(t, p, label): med["total"] for t, p, label, med in rows}
    for threads in args.threads:
        entries = totals.get((threads, "quick", default_label))
        every = totals.get((threads, "quick", f"exact cached, all {model.state_dim} outputs"))
        if entries and every:
            lines.append(
                f"{threads} thread(s), quick: computing only the cost's σ entries takes {entries:.1f} ms per step "
                f"against {every:.1f} ms for all outputs ({every / entries:.2f}×)."
            )
    if slow:
        lines.append(f"Best exact-path step: {best:.1f} ms; gpytorch's path: {min(slow):.0f} ms ({min(slow) / best:.1f}× slower).")
    if accuracy:
        lines += [
            "",
            f"Error of the variance stride against stride 1, β = 2, with {accuracy_source}; σ error over all "
            f"1000 × 40 rollout points and the cost's σ entries; Δcost in units of λ = {mppi_cfg.temperature:g}; "
            "Δu: one MPPI command from each state with the same seed, as a fraction of the control's half-range.",
            "",
            "| stride | σ evaluated at | σ rel. error median | p95 | max | abs Δcost/λ median | p95 | max | Δu median | max |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for a in accuracy:
            lines.append(
                f"| {a['stride']} | {a['knots']} of 40 steps | {a['sigma'][0]:.1e} | {a['sigma'][1]:.1e} | {a['sigma'][2]:.1e} | "
                f"{a['cost'][0]:.2f} | {a['cost'][1]:.2f} | {a['cost'][2]:.2f} | {a['du'][0]:.3f} | {a['du'][1]:.3f} |"
            )
    publish("Control step (ensemble + GP-UKF + MPPI)", lines, "performance.md", load, args.write)


if __name__ == "__main__":
    main()
