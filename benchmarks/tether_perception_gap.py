"""Where does the tether lose its success between true-state MPPI and LVSPC: in perception or in filtering?

True-state MPPI reaches 37/40 test tasks (docs/tether.md); LVSPC without learning (nominal ρ, no GP) ~0.73.
This runs the runner's own controller (``Controller.rollout``: GP-UKF → MPPI, the `quick` preset, nominal ρ,
no GP, β = 0) on the 10 test tasks, with the ensemble replaced by an *oracle perception*: the env's true
cart-pole observation y = [x_cart, x_mass, y_mass] as μʸ and a fixed σʸ, so that the filter's sampled
observation is unbiased white noise of that σ. σʸ = 1 cm measures what the filter (velocities estimated from
positions) costs; larger σʸ, what white perception noise of that size costs. ``--ensemble CHECKPOINT`` (repeatable)
adds a trained ensemble on the env's images, in the same run, with its mass error in closed loop. Writes the "Perception gap" section of
docs/results/tether.md with ``--write``.

    ./dev python benchmarks/tether_perception_gap.py --sigmas 0.01 0.03 0.06 --seeds 0 1 2 3 --write
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from tether_pairing import cartpole_state  # noqa: E402

from lvspc_core.config import resolve_config  # noqa: E402
from lvspc_core.perception.ensemble import load_ensemble  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.runner import Controller, evaluate  # noqa: E402
from lvspc_tether.geometry import TAUT_FRACTION as TAUT  # noqa: E402


class Observed:
    """The tether env, recording the true observation and the tether's extension of every step; with
    ``oracle`` its image is replaced by the true observation (what the oracle perception reads)."""

    def __init__(self, env: Any, oracle: bool) -> None:
        self.env = env
        self.oracle = oracle
        self.episodes: list[list[tuple[np.ndarray, float]]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def _seen(self, obs: np.ndarray, info: dict) -> np.ndarray:
        y = cartpole_state(info)[:3]
        self.episodes[-1].append((y, float(info["tether_extension"])))
        return y.astype(np.float32) if self.oracle else obs

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        self.episodes.append([])
        return self._seen(obs, info), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._seen(obs, info), reward, terminated, truncated, info


class OraclePerception:
    """Stands in for the ensemble: μʸ = the true observation, σʸ fixed (the filter samples y around it)."""

    def __init__(self, sigma: float) -> None:
        self.sigma = float(sigma)

    def predict(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return y, torch.full_like(y, self.sigma**2)


class Recorded:
    """A perception whose every (μʸ, σʸ²) is kept, to pair with the true observation of the same step."""

    def __init__(self, perception: Any) -> None:
        self.perception = perception
        self.outputs: list[tuple[np.ndarray, np.ndarray]] = []

    def predict(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, var = self.perception.predict(images)
        self.outputs.append((mu[0].detach().cpu().numpy().astype(np.float64), var[0].detach().cpu().numpy().astype(np.float64)))
        return mu, var


def evaluate_mode(pairing, config, perception, oracle: bool) -> tuple[dict[str, Any], list[dict[str, np.ndarray]]]:
    """One evaluation on the test tasks, and per episode, for every step it acted on, the mass error
    ``‖μʸ_mass − mass‖``, the ensemble's ``‖σʸ_mass‖``, the tether's extension; and whether it succeeded."""
    recorded = Recorded(perception)
    controller = Controller(pairing, config, recorded, torch.device("cpu"), torch.float32)
    env = Observed(pairing.env.factory(), oracle)
    try:
        result = evaluate(controller, env, env.test_tasks(), 0.0, config.max_steps or pairing.env.max_steps)
    finally:
        env.close()
    episodes, start = [], 0
    for seen, task in zip(env.episodes, result["tasks"]):
        acted = seen[: task["steps"]]  # the last observation (after the final action) was never predicted
        mu = np.stack([m for m, _ in recorded.outputs[start : start + len(acted)]])
        var = np.stack([v for _, v in recorded.outputs[start : start + len(acted)]])
        start += len(acted)
        true = np.stack([y for y, _ in acted])
        episodes.append(
            {
                "error": np.linalg.norm(mu[:, 1:3] - true[:, 1:3], axis=1),
                "sigma": np.sqrt(var[:, 1:3].sum(axis=1)),
                "extension": np.array([e for _, e in acted]),
                "success": task["success"],
            }
        )
    return result, episodes


def error_row(label: str, episodes: list[dict[str, np.ndarray]]) -> str:
    """Median (90th percentile) mass error in cm: all steps, taut, slack, and the last 5 steps of failed and
    of successful episodes; and the median ‖σʸ_mass‖ the filter was told, taut and slack."""

    def stat(errors: list[np.ndarray]) -> str:
        e = np.concatenate(errors) if errors else np.array([])
        return f"{100 * np.median(e):.1f} ({100 * np.percentile(e, 90):.1f})" if e.size else "—"

    taut = [ep["error"][ep["extension"] >= TAUT] for ep in episodes]
    slack = [ep["error"][ep["extension"] < TAUT] for ep in episodes]
    failed = [ep["error"][-5:] for ep in episodes if not ep["success"]]
    won = [ep["error"][-5:] for ep in episodes if ep["success"]]
    share = np.mean(np.concatenate([ep["extension"] < TAUT for ep in episodes]))
    sigma = {
        kind: 100 * np.median(np.concatenate([ep["sigma"][(ep["extension"] >= TAUT) == (kind == "taut")] for ep in episodes]))
        for kind in ("taut", "slack")
    }
    return (
        f"| {label} | {stat([ep['error'] for ep in episodes])} | {stat(taut)} | {stat(slack)} | {100 * share:.0f} % "
        f"| {stat(failed)} | {stat(won)} | {sigma['taut']:.1f} / {sigma['slack']:.1f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sigmas", type=float, nargs="*", default=[0.01, 0.03, 0.06], help="oracle σʸ (m); none: no oracle")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3], help="controller seeds")
    parser.add_argument(
        "--ensemble", type=Path, action="append", default=[], help="also evaluate this ensemble checkpoint (repeatable)"
    )
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    pairing = load_plugins(strict=True).pairing("cartpole", "tether")
    modes: list[tuple[str, Any, bool]] = [(f"oracle, σʸ = {s:g} m", OraclePerception(s), True) for s in args.sigmas]
    for checkpoint in args.ensemble:
        ensemble = load_ensemble(checkpoint, pairing.model, pairing.renderer.image_spec, torch.device("cpu"))
        modes.append((f"ensemble `{checkpoint}`", ensemble, False))
    rows, error_rows = [], []
    for label, perception, oracle in modes:
        rates, failures, episodes = [], {}, []
        for seed in args.seeds:
            config = resolve_config("quick", overrides={"model": "cartpole", "env": "tether", "variant": "no-gp", "seed": seed})
            result, seen = evaluate_mode(pairing, config, perception, oracle)
            episodes += seen
            rates.append(result["success_rate"])
            for task in result["tasks"]:
                if not task["success"]:
                    failures[task["failure_reason"]] = failures.get(task["failure_reason"], 0) + 1
            print(f"{label}, seed {seed}: {result['success_rate']:.1f}", file=sys.stderr)
        n = len(episodes)
        mean = sum(ep["success"] for ep in episodes) / n
        se = float(np.sqrt(mean * (1 - mean) / n))
        failed = ", ".join(f"{k} {v}" for k, v in sorted(failures.items(), key=str)) or "none"
        rows.append(f"| {label} | {', '.join(f'{r:.1f}' for r in rates)} | {mean:.2f} ± {se:.2f} | {failed} |")
        if not oracle:
            error_rows.append(error_row(label, episodes))
    lines = [
        "The runner's controller (GP-UKF → MPPI, `quick`, nominal ρ, no GP, β = 0) on the 10 test tasks, with",
        "the ensemble replaced by an oracle: μʸ = the env's true [x_cart, x_mass, y_mass], σʸ fixed, so the",
        "filter is fed unbiased white noise of that σ. Mean ± binomial standard error over all episodes.",
        "",
        "| perception | success per seed | mean | failures |",
        "|---|---|---:|---|",
        *rows,
        "",
        *(
            [
                f"Mass-position error of μʸ on the steps acted on, cm, median (90th percentile); taut: tether extension "
                f"≥ {TAUT}; last 5: the final 5 steps of failed and of successful episodes; ‖σʸ‖: the median std the "
                "ensemble reported for the mass position (what the filter weighs the error by):",
                "",
                "| perception | all | taut | slack | slack steps | last 5, failed | last 5, succeeded | ‖σʸ‖ taut / slack |",
                "|---|---|---|---|---:|---|---|---|",
                *error_rows,
                "",
            ]
            if error_rows
            else []
        ),
        f"{time.perf_counter() - started:.0f} s in all.",
    ]
    publish("Perception gap", lines, "results/tether.md", load_before, args.write)


if __name__ == "__main__":
    main()
