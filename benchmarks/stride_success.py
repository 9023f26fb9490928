"""What does the variance stride cost in success? A finished run's controller on its test tasks, per stride.

``MPPIConfig.variance_stride = s`` evaluates the GP's σ on every s-th rollout step and interpolates between
(``benchmarks/bench_control_step.py`` measures its error on σ, on the sample costs and on the command). This
measures the closed-loop effect: it restores a finished run's controller (its ensemble, final ρ and fitted GP),
evaluates it on the env's test tasks at the run's β_max (or ``--beta``) with each stride and each controller seed, and reports
the success rate and the wall time per step. Different strides drive different trajectories, so
each evaluation is a sample: read differences against the spread over seeds.

    ./dev python benchmarks/stride_success.py RUN_DIR --strides 1 4 --seeds 0 1 2 [--compile-dynamics] [--write]

``--write`` records the section "Variance stride in closed loop" in docs/performance.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun  # noqa: E402

from lvspc_core.runner import evaluate  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a finished run directory of a variant with a GP")
    parser.add_argument("--strides", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="controller seeds")
    parser.add_argument("--compile-dynamics", action="store_true", help="compile_dynamics = true")
    parser.add_argument("--beta", type=float, help="the uncertainty weight (default: the run's β_max; 0: no σ term)")
    parser.add_argument("--write", action="store_true", help="record the section in docs/performance.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    run = FinishedRun(args.run)
    stored, summary, pairing = run.config, run.summary, run.pairing
    if not run.has_gp:
        parser.error(f"{args.run} has no fitted GP (variant {stored.variant}): the stride changes nothing there")
    beta = summary["beta_max"] if args.beta is None else args.beta
    rows, tasks = [], 0
    for stride in args.strides:
        rates, seconds, steps = [], 0.0, 0
        for seed in args.seeds:
            config = stored.model_copy(
                update={"compile_dynamics": args.compile_dynamics, "mppi": stored.mppi.model_copy(update={"variance_stride": stride})}
            )
            controller = run.controller(seed, config)
            env = pairing.env.factory()
            tick = time.perf_counter()
            try:
                result = evaluate(controller, env, env.test_tasks(), beta, config.max_steps or pairing.env.max_steps)
            finally:
                env.close()
            seconds += time.perf_counter() - tick
            steps += sum(task["steps"] for task in result["tasks"])
            tasks = len(result["tasks"])
            rates.append(result["success_rate"])
            print(f"stride {stride} seed {seed}: success {result['success_rate']:.0%}", flush=True)
        rows.append((stride, rates, 1e3 * seconds / max(1, steps)))

    lines = [
        f"The controller of `{args.run}` ({stored.variant}, seed {stored.seed}, after {summary['episodes']} episodes: "
        f"its ensemble, final ρ and GP with {stored.gp.inducing_points} inducing points) on the "
        f"{tasks} test tasks at β = {beta:g} (the run's β_max: {summary['beta_max']:g}), "
        f"controller seeds {', '.join(map(str, args.seeds))}, compile_dynamics = {str(args.compile_dynamics).lower()}, "
        "1 torch thread.",
        "",
        "| variance stride | success per seed | mean | wall time per step (ms, env included) |",
        "|---:|---|---:|---:|",
    ]
    for stride, rates, ms in rows:
        lines.append(f"| {stride} | {', '.join(f'{r:.1f}' for r in rates)} | {statistics.mean(rates):.2f} | {ms:.0f} |")
    publish("Variance stride in closed loop", lines, "performance.md", load, args.write)


if __name__ == "__main__":
    main()
