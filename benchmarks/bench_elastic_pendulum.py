"""The elastic pendulum's torch dynamics against the cart-pole's: one MPPI rollout, 1000 samples × 40 steps.

    ./dev python -m benchmarks.bench_elastic_pendulum [--samples 1000] [--horizon 40] [--repeats 20] [--fused] [--write]

MPPI evaluates the dynamics once per sample and step of every command, so this is the model's price in the
control loop. Both models at nominal ρ, from states near the hanging rest with random commands, float32,
under ``torch.inference_mode()``; *fused* adds the torch.compile'd functions (compiled before timing, which
takes minutes on a busy CPU). ``--write`` records the result in docs/models.md (section "Elastic pendulum:
time per rollout").
"""

from __future__ import annotations

import argparse
import os

import torch

from benchmarks._timing import median_seconds, rollout
from benchmarks._report import parse_args, publish
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.symbolic import SymbolicDynamics

MODELS = ("cartpole", "elastic_pendulum")




def hanging_states(model_name: str, samples: int, generator: torch.Generator) -> torch.Tensor:
    """The mass about 1 m below the cart with a small spread; zero velocities (both models' layouts)."""
    dim = 5 if model_name == "cartpole" else 6
    z0 = torch.zeros(samples, dim)
    z0[:, 1] = 0.3 * torch.rand(samples, generator=generator) - 0.15
    z0[:, 2] = -torch.sqrt(1.0 - z0[:, 1] ** 2)
    return z0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--fused", action="store_true", help="also time the torch.compile'd dynamics")
    args = parse_args(parser, threads=1)

    load_before = os.getloadavg()[0]
    registry = load_plugins(strict=True)
    generator = torch.Generator().manual_seed(args.seed)
    controls = torch.rand((args.samples, args.horizon, 1), generator=generator) * 2 - 1
    cases = []
    for name in MODELS:
        model = registry.model(name)
        rho = torch.as_tensor(model.nominal_parameters, dtype=torch.float32)
        cases.append((name, SymbolicDynamics.from_model(model), hanging_states(name, args.samples, generator), rho))
    rows = []
    with torch.inference_mode():
        # Every eager timing before any compilation: inductor's compile workers would load the CPU meanwhile.
        eager = [median_seconds(lambda: rollout(dyn, z0, controls, rho), args.repeats) for _, dyn, z0, rho in cases]
        for (name, dyn, z0, rho), t_eager in zip(cases, eager, strict=True):
            fused, diff = None, None
            if args.fused:
                diff = (rollout(dyn.fused, z0, controls, rho) - rollout(dyn, z0, controls, rho)).abs().max().item()
                fused = median_seconds(lambda: rollout(dyn.fused, z0, controls, rho), args.repeats)
            rows.append((name, dyn.function.n_instructions(), t_eager, fused, diff))
            print(rows[-1], flush=True)

    base = {"eager": rows[0][2], "fused": rows[0][3]}
    lines = [
        f"One MPPI rollout, {args.samples} samples × {args.horizon} steps at nominal ρ, float32, "
        f"{torch.get_num_threads()} torch thread(s), median of {args.repeats}; the ratio is to the cart-pole.",
        "",
        "| model | CasADi instructions per step | eager (ms) | ratio | fused (ms) | ratio | max abs diff, fused vs eager |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, instructions, eager, fused, diff in rows:
        fused_cells = (
            f"{1e3 * fused:.1f} | {fused / base['fused']:.2f}× | {diff:.1e}" if fused is not None else "not timed | – | –"
        )
        lines.append(f"| `{name}` | {instructions} | {1e3 * eager:.1f} | {eager / base['eager']:.2f}× | {fused_cells} |")
    publish("Elastic pendulum: time per rollout", lines, "models.md", load_before, args.write)


if __name__ == "__main__":
    main()
