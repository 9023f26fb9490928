"""Why do rope episodes fail? Snagging, the ensemble's σʸ and the GP's σᶻ on snagged frames, and the goal.

The paper's rope result rests on this: a rope caught on a protrusion does not look like a rigid link, so the
ensemble should be less sure of it (σʸ up), and the GP, trained on the filter's view of those frames, should
then predict high σᶻ in the states that lead there, which MPPI avoids. Here the GP's σᶻ is flat on this pair
(docs/results/rope.md). This says which link of the chain breaks: it restores finished rigid_link/rope
controllers, evaluates them on the env's test tasks with the controller seeds given, and pairs every
decision with the env's info of the frame it read (snag contacts, true gripper positions, rope centre). Per
group of frames, snagged or free, it reports the ensemble's ‖σʸ‖, its error ‖μʸ − true [p_L, p_R]‖, the
rope centre's distance from the grippers' midpoint (how unlike a straight link the rope is), and, for runs
with a GP, the one-step ‖σᶻ‖ of the first planned step; and the AUC of each for telling snagged frames from
free ones (0.5: no sign; 1: every snagged frame above every free one). Per outcome (success, time limit) it
also reports how often the episode snagged, and where the belief's link centre (the grippers' midpoint, which
the cost scores) and the true rope centre were against the goal: the fraction of decisions at which the
belief's centre was inside the goal radius while the rope's centre was not (the cost then sees the task done),
how often the cost's collision check puts the belief's link, and the true one, inside an obstacle (the plan
then pays 100 a step wherever it goes), and how close each centre came to the goal.

``--refit OBJECTIVE`` also fits a GP with that ``GPConfig.objective`` (e.g. ``elbo``, the paper's) on each
run's data set D and final ρ, and reports its one-step ‖σᶻ‖ at the same decisions (belief mean, action
taken): would a GP trained that way mark the snagged frames?

    ./dev python benchmarks/rope_failures.py RUN_DIR [RUN_DIR ...] --seeds 0 1 [--refit elbo] [--write [--section TITLE]]

``--write`` records the section "Why rope episodes fail" (or ``--section``'s) in docs/results/rope.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun, Observed, fit_gp, learned_dynamics, stored_data  # noqa: E402

from lvspc_core.learning.gp import TransitionGP  # noqa: E402
from lvspc_core.runner import evaluation_seed  # noqa: E402

F64 = torch.float64

#: The columns: name → what the table calls it.
MEASURES = {
    "sigma_y": "‖σʸ‖ (m)",
    "error": "‖μʸ − true‖ (m)",
    "bend": "rope centre to gripper midpoint (m)",
    "sigma_z": "one-step ‖σᶻ‖ of the plan (m)",
    "sigma_z_refit": "one-step ‖σᶻ‖, GP refitted with --refit (m)",
}


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a random positive > a random negative), ties counting ½ (the Mann–Whitney U statistic over n·m)."""
    if positive.size == 0 or negative.size == 0:
        return float("nan")
    diff = positive[:, None] - negative[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def refit_gp(run: FinishedRun, objective: str, seed: int) -> TransitionGP:
    """A GP fitted with ``objective`` on the run's D and final ρ, its other settings the run's."""
    model = run.pairing.model
    return fit_gp(model, run.config, learned_dynamics(model, run.state), stored_data(run.state), objective, seed)


def in_collision(cost: Any, z: np.ndarray) -> bool:
    """Whether the task cost counts the rigid link ``z [6]`` as touching an obstacle or the table."""
    states = torch.as_tensor(z, dtype=torch.float32).reshape(1, 1, -1)
    return bool(cost.terms(states, torch.zeros_like(states), torch.zeros_like(states), 0.0)["collision"].item() > 0)


def frame_rows(
    frames: list[dict], infos: list[dict], actions: np.ndarray, cost: Any, has_gp: bool, refit: TransitionGP | None
) -> list[dict[str, float]]:
    """One row per decision: ``frames[t]`` was made from the observation that came with ``infos[t]``."""
    rows = []
    if refit is not None and frames:
        with torch.no_grad():
            beliefs = torch.as_tensor(np.stack([f["belief"] for f in frames]), dtype=F64)
            refit_sigma = refit.variance(beliefs, torch.as_tensor(actions, dtype=F64)).sqrt().norm(dim=-1).numpy()
    for t, (frame, info) in enumerate(zip(frames, infos)):
        grippers = np.asarray(info["gripper_positions"], dtype=float).reshape(-1)
        midpoint = 0.5 * (grippers[:3] + grippers[3:])
        goal = np.asarray(info["task"]["goal"], dtype=float)
        radius = float(info["task"]["goal_radius"])
        belief = np.asarray(frame["belief"], dtype=float)
        rows.append(
            {
                "snagged": bool(info["events"]["snagged"]),
                "belief_in_goal": bool(np.linalg.norm(0.5 * (belief[:3] + belief[3:]) - goal) <= radius),
                "rope_in_goal": bool(np.linalg.norm(np.asarray(info["rope_centre"], dtype=float) - goal) <= radius),
                "midpoint_in_goal": bool(np.linalg.norm(midpoint - goal) <= radius),
                "belief_goal_distance": float(np.linalg.norm(0.5 * (belief[:3] + belief[3:]) - goal)),
                "belief_height": float(0.5 * (belief[1] + belief[4])),
                "rope_goal_distance": float(np.linalg.norm(np.asarray(info["rope_centre"], dtype=float) - goal)),
                "belief_collides": in_collision(cost, belief),
                "link_collides": in_collision(cost, grippers),
                "sigma_y": float(np.linalg.norm(frame["sigma_y"])),
                "error": float(np.linalg.norm(frame["mu_y"] - grippers)),
                "bend": float(np.linalg.norm(np.asarray(info["rope_centre"], dtype=float) - midpoint)),
                "sigma_z": float(np.linalg.norm(frame["plan_sigma"][0])) if has_gp else float("nan"),
                "sigma_z_refit": float(refit_sigma[t]) if refit is not None else float("nan"),
            }
        )
    return rows


def closest(episodes: list[list[dict]], key: str, then: str | None = None) -> str:
    """Median over episodes of the smallest ``key`` within each (with ``then``: of ``then`` at that decision)."""
    if not episodes:
        return "–"
    picks = [min(e, key=lambda r: r[key]) for e in episodes]
    return f"{np.median([r[then or key] for r in picks]):.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished rigid_link/rope run directories")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="controller seeds per run")
    parser.add_argument("--refit", metavar="OBJECTIVE", help="also refit each run's GP with this objective (e.g. elbo)")
    parser.add_argument("--write", action="store_true", help="record the section --section in docs/results/rope.md")
    parser.add_argument("--section", default="Why rope episodes fail", help="the section's title (default: %(default)s)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    rows: list[dict[str, float]] = []
    outcomes: dict[str, list[list[dict]]] = {"success": [], "time limit": []}  # outcome → its episodes' rows
    for path in args.runs:
        run = FinishedRun(path)
        refit = refit_gp(run, args.refit, args.seeds[0]) if args.refit else None
        for seed in args.seeds:
            controller = run.controller(seed)
            env = Observed(run.pairing.env.factory())
            try:
                for i, task in enumerate(env.test_tasks()):
                    result = controller.rollout(env, task, evaluation_seed(i), float(run.summary["beta_max"]), run.config.max_steps or env.max_steps, record=True)
                    cost = controller.cost_spec.factory(task, "cpu", torch.float32)
                    episode_rows = frame_rows(result.frames, env.infos, result.trajectory.u, cost, run.has_gp, refit)
                    rows.extend(episode_rows)
                    outcomes["success" if result.success else "time limit"].append(episode_rows)
                    print(f"{path.name} seed {seed} task {i}: success {result.success}, {len(episode_rows)} frames, "
                          f"{sum(r['snagged'] for r in episode_rows)} snagged", flush=True)
            finally:
                env.close()

    snagged = [r for r in rows if r["snagged"]]
    free = [r for r in rows if not r["snagged"]]
    lines = [
        f"Controllers: {', '.join(f'`{p}`' for p in args.runs)}; controller seeds {', '.join(map(str, args.seeds))}; "
        f"each at its run's β_max{f'; GP refitted with `{args.refit}`' if args.refit else ''}. {len(rows)} decisions, {len(snagged)} of them on a snagged frame.",
        "",
        "| outcome | episodes | with a snag | snagged at the last decision | decisions snagged | belief's centre in the goal, rope's not | "
        "true grippers' midpoint in the goal, rope's not | belief's link in collision | true link in collision | "
        "closest approach, belief's centre / rope's centre (m, median) | belief's centre height there (m, median) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, group in outcomes.items():
        flat = [r for episode in group for r in episode]
        share = lambda key: sum(r[key] and not r["rope_in_goal"] for r in flat) / max(1, len(flat))  # noqa: E731
        lines.append(
            f"| {name} | {len(group)} | {sum(any(r['snagged'] for r in e) for e in group)} | {sum(e[-1]['snagged'] for e in group if e)} | "
            f"{sum(r['snagged'] for r in flat) / max(1, len(flat)):.2f} | {share('belief_in_goal'):.2f} | {share('midpoint_in_goal'):.2f} | "
            f"{sum(r['belief_collides'] for r in flat) / max(1, len(flat)):.2f} | {sum(r['link_collides'] for r in flat) / max(1, len(flat)):.2f} | "
            f"{closest(group, 'belief_goal_distance')} / {closest(group, 'rope_goal_distance')} | "
            f"{closest(group, 'belief_goal_distance', 'belief_height')} |"
        )
    lines += [
        "",
        "| measure | snagged: median [p10, p90] | free: median [p10, p90] | AUC snagged vs free |",
        "|---|---:|---:|---:|",
    ]
    for key, label in MEASURES.items():
        pos = np.array([r[key] for r in snagged])
        neg = np.array([r[key] for r in free])
        if np.isnan(pos).all() or np.isnan(neg).all() or pos.size == 0 or neg.size == 0:
            continue
        band = lambda a: f"{np.median(a):.4f} [{np.percentile(a, 10):.4f}, {np.percentile(a, 90):.4f}]"  # noqa: E731
        lines.append(f"| {label} | {band(pos)} | {band(neg)} | {auc(pos, neg):.2f} |")
    sig = np.array([r["sigma_y"] for r in rows])
    for key in ("error", "bend"):
        other = np.array([r[key] for r in rows])
        lines.append("")
        lines.append(f"Spearman correlation of ‖σʸ‖ with {MEASURES[key]} over all decisions: "
                     f"{np.corrcoef(np.argsort(np.argsort(sig)), np.argsort(np.argsort(other)))[0, 1]:.2f}.")
    publish(args.section, lines, "results/rope.md", load, args.write)


if __name__ == "__main__":
    main()
