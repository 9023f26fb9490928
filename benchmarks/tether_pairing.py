"""Is the cart-pole a sound simple model of the tethered mass? Prediction error when taut versus slack.

From matched initial states (the cart-pole state read off the env's true state), drive the MuJoCo tethered
mass and the ``cartpole`` simple model (through ``SymbolicDynamics``) with the same action sequences, and
report the error of the predicted mass position after 1, 5 and 10 steps, split by whether the tether stayed
taut (pivot–mass distance ≥ 0.97 · rest length at every step of the window) or went slack. Windows in which
the cart reaches an end stop of the slider (which the cart-pole does not model) are reported apart.

Two parameter vectors are used: the cart-pole's nominal ρ, and ρ fitted by least squares on the 1-step
mass-position error of *taut* windows of the first half of the episodes (what system identification would
find from taut data); errors are reported on the second half only. Components come through the plugin
registry, as a user would load them. Writes docs/img/tether_pairing.png, docs/img/tether_frames.png and a
results block in docs/tether.md.

    ./dev python benchmarks/tether_pairing.py            # ~1 min on a loaded 2-core machine
    ./dev python benchmarks/tether_pairing.py --episodes 8 --no-write   # quick look
    ./dev python benchmarks/tether_pairing.py --mppi     # + true-state MPPI on the test tasks (~2 min more)
    ./dev python benchmarks/tether_pairing.py --stop 0,10 --margin-seeds 0-3   # one cost study (also --margins, --slack)
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from scipy.optimize import least_squares

from lvspc_core.plugins import load_plugins
from lvspc_core.symbolic import SymbolicDynamics

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "tether.md"
IMG = ROOT / "docs" / "img"
BEGIN, END = "<!-- tether_pairing:begin -->", "<!-- tether_pairing:end -->"
HORIZONS = (1, 5, 10)
#: A target above the rail, out of the tether's reach: episodes run their full length with no event.
FAR_TASK = {"goal": [0.0, 1.5], "radius": 0.12}
#: A window in which the cart comes this close to an end stop (|x| ≥ 1.19 m of the ±1.2 m travel) is "at a stop".
STOP = 1.19


@dataclass
class Episodes:
    """Per episode e and step t (t = 0 is the reset): states read from the env and the actions applied."""

    z: np.ndarray  # [E, T+1, 5] cart-pole state of the env
    mass: np.ndarray  # [E, T+1, 2] true mass centre
    extension: np.ndarray  # [E, T+1] pivot–mass distance / rest length
    u: np.ndarray  # [E, T, 1]
    frames: np.ndarray  # [E, T+1, 1, 64, 64] env camera images


def cartpole_state(info: dict) -> np.ndarray:
    """z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] of an env state; θ̇ from the cart-to-mass vector's rotation."""
    cart, mass = info["cart_position"], info["mass_position"]
    rel = mass - cart
    rel_v = info["mass_velocity"] - np.array([info["cart_velocity"], 0.0])
    omega = (rel[0] * rel_v[1] - rel[1] * rel_v[0]) / float(rel @ rel)
    return np.array([cart[0], mass[0], mass[1], info["cart_velocity"], omega])


#: Episode kinds, in turn: smooth random forces, jerky ones, and energy pumping (swings the mass up high,
#: where the tether goes slack when the mass outruns it or falls back).
KINDS = ("smooth", "jerky", "pumping")


def collect(env_factory, episodes: int, steps: int, seed: int) -> Episodes:
    """Random correlated forces plus a weak leash to the rail's centre; see KINDS."""
    rng = np.random.default_rng(seed)
    env = env_factory()
    zs, masses, exts, us, frames = [], [], [], [], []
    for e in range(episodes):
        kind = KINDS[e % len(KINDS)]
        sigma = {"smooth": rng.uniform(0.2, 0.8), "jerky": rng.uniform(0.7, 1.0), "pumping": 0.3}[kind]
        corr = rng.uniform(0.0, 0.4) if kind == "jerky" else rng.uniform(0.6, 0.95)
        pump = rng.uniform(0.5, 2.0) if kind == "pumping" else 0.0
        obs, info = env.reset(seed=seed * 1000 + e, options={"task": FAR_TASK})
        z, m, x, u, f = [cartpole_state(info)], [info["mass_position"]], [info["tether_extension"]], [], [obs]
        xi = 0.0
        for _ in range(steps):
            xi = corr * xi + np.sqrt(1 - corr**2) * sigma * rng.standard_normal()
            # pumping: cart acceleration against θ̇·cos θ feeds energy into the swing
            state = z[-1]
            cos_theta = -state[2] / max(np.hypot(state[1] - state[0], state[2]), 1e-6)
            a = xi - pump * state[4] * cos_theta - 0.8 * info["cart_position"][0] - 0.2 * info["cart_velocity"]
            a = float(np.clip(a, -1, 1))
            obs, _, terminated, truncated, info = env.step(np.array([a]))
            z.append(cartpole_state(info))
            m.append(info["mass_position"])
            x.append(info["tether_extension"])
            u.append([a])
            f.append(obs)
            if terminated or truncated:
                raise RuntimeError(f"episode {e} ended early at a far target: {info['events']}")
        zs.append(z), masses.append(m), exts.append(x), us.append(u), frames.append(f)
    env.close()
    return Episodes(*(np.asarray(v) for v in (zs, masses, exts, us, frames)))


def predict(dyn: SymbolicDynamics, data: Episodes, rho: np.ndarray, horizon: int) -> np.ndarray:
    """Predicted mass positions ``[E, S, horizon, 2]`` from every start s (S = T + 1 − horizon)."""
    e, t1 = data.z.shape[:2]
    starts = t1 - horizon
    z0 = torch.as_tensor(data.z[:, :starts].reshape(-1, 5))
    idx = np.arange(starts)[:, None] + np.arange(horizon)[None]
    u = torch.as_tensor(data.u[:, idx].reshape(-1, horizon, 1))
    with torch.no_grad():
        traj = dyn.rollout(z0, u, torch.as_tensor(rho, dtype=torch.float64)).numpy()
    return traj[:, 1:, 1:3].reshape(e, starts, horizon, 2)


def errors(dyn: SymbolicDynamics, data: Episodes, rho: np.ndarray, taut_fraction: float) -> dict:
    """Per horizon h: mass-position errors of taut and slack windows (t .. t+h)."""
    out = {}
    hmax = max(HORIZONS)
    pred = predict(dyn, data, rho, hmax)
    starts = pred.shape[1]
    for h in HORIZONS:
        truth = data.mass[:, h : h + starts]
        err = np.linalg.norm(pred[:, :, h - 1] - truth, axis=-1)
        window = np.stack([data.extension[:, s : s + h + 1].min(axis=1) for s in range(starts)], axis=1)
        reach = np.stack([np.abs(data.z[:, s : s + h + 1, 0]).max(axis=1) for s in range(starts)], axis=1)
        stop = reach >= STOP  # the cart-pole has no end stops: its own kind of mismatch, kept apart
        taut = (window >= taut_fraction) & ~stop
        out[h] = {"taut": err[taut], "slack": err[~taut & ~stop], "at a stop": err[stop]}
    return out


def fit_rho(dyn: SymbolicDynamics, data: Episodes, rho0: np.ndarray, bounds, taut_fraction: float) -> np.ndarray:
    """ρ minimising the mass-position error over taut 10-step windows (scipy least squares, in the box).

    Multi-step windows, as system identification uses: one-step errors are dominated by how well θ̇ is read
    off the state and barely constrain the masses.
    """
    h = max(HORIZONS)
    starts = data.z.shape[1] - h
    idx = np.arange(starts)[:, None] + np.arange(h)[None]
    window = np.stack([data.extension[:, s : s + h + 1].min(axis=1) for s in range(starts)], axis=1)
    reach = np.stack([np.abs(data.z[:, s : s + h + 1, 0]).max(axis=1) for s in range(starts)], axis=1)
    taut = ((window >= taut_fraction) & (reach < STOP)).reshape(-1)
    z0 = torch.as_tensor(data.z[:, :starts].reshape(-1, 5))[taut]
    u = torch.as_tensor(data.u[:, idx].reshape(-1, h, 1))[taut]
    truth = data.mass[:, idx + 1].reshape(-1, h, 2)[taut]

    def residual(rho: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            traj = dyn.rollout(z0, u, torch.as_tensor(rho)).numpy()
        return (traj[:, 1:, 1:3] - truth).reshape(-1)

    lo, hi = bounds
    return least_squares(residual, np.clip(rho0, lo, hi), bounds=(lo, hi), diff_step=1e-4).x


def summary(err: np.ndarray) -> str:
    """mean | median | 90th pct (cm, over finite predictions) | windows | diverged (non-finite predictions)."""
    ok = err[np.isfinite(err)]
    bad = err.size - ok.size
    if ok.size == 0:
        return f"— | — | — | {err.size} | {bad}"
    return f"{np.mean(ok) * 100:.1f} | {np.median(ok) * 100:.1f} | {np.percentile(ok, 90) * 100:.1f} | {err.size} | {bad}"


def plot(results: dict[str, dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.6))
    styles = {"taut": "-", "slack": "--", "at a stop": ":"}
    for (label, res), colour in zip(results.items(), ("C0", "C3")):
        for kind, ls in styles.items():
            finite = [res[h][kind][np.isfinite(res[h][kind])] for h in HORIZONS]
            med = [np.median(e) * 100 if e.size else np.nan for e in finite]
            q = [np.percentile(e, [25, 75]) * 100 if e.size else (np.nan, np.nan) for e in finite]
            ax.plot(HORIZONS, med, ls, color=colour, marker="o", label=f"{kind}, {label}")
            ax.fill_between(HORIZONS, [a for a, _ in q], [b for _, b in q], color=colour, alpha=0.12 if kind == "taut" else 0.05)
    ax.set_xlabel("prediction horizon (steps of 0.05 s)")
    ax.set_ylabel("mass position error (cm), median & IQR")
    ax.set_yscale("log")
    ax.set_xticks(HORIZONS)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax.set_title("cart-pole prediction of the tethered mass")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def frames_figure(data: Episodes, renderer, path: Path, seed: int) -> None:
    """Row 1: env camera images; rows 2–3: the matched cart-pole states under two random appearances."""
    rng = np.random.default_rng(seed)
    picks = []
    slack = np.argwhere(data.extension < 0.9)
    taut = np.argwhere(data.extension > 0.99)
    for e, t in list(taut[rng.choice(len(taut), 3, replace=False)]) + list(slack[rng.choice(len(slack), 3, replace=False)] if len(slack) >= 3 else []):
        picks.append((int(e), int(t)))
    states = np.stack([data.z[e, t] for e, t in picks])
    renders = [renderer.render(states, renderer.sample_appearance(rng, len(picks))) for _ in range(2)]
    fig, axes = plt.subplots(3, len(picks), figsize=(1.5 * len(picks), 4.9))
    for j, (e, t) in enumerate(picks):
        kind = "taut" if data.extension[e, t] > 0.99 else "slack"
        axes[0, j].set_title(f"env ({kind})", fontsize=8)
        for i, img in enumerate([data.frames[e, t, 0], renders[0][j, 0], renders[1][j, 0]]):
            axes[i, j].imshow(img, cmap="gray", vmin=0, vmax=1)
            axes[i, j].set_xticks([]), axes[i, j].set_yticks([])
    axes[1, 0].set_ylabel("cart-pole A", fontsize=8)
    axes[2, 0].set_ylabel("cart-pole B", fontsize=8)
    axes[0, 0].set_ylabel("tether env", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


MPPI_BEGIN, MPPI_END = "<!-- tether_mppi:begin -->", "<!-- tether_mppi:end -->"
MARGIN_BEGIN, MARGIN_END = "<!-- tether_margin:begin -->", "<!-- tether_margin:end -->"
SLACK_BEGIN, SLACK_END = "<!-- tether_slack:begin -->", "<!-- tether_slack:end -->"
STOP_BEGIN, STOP_END = "<!-- tether_stop:begin -->", "<!-- tether_stop:end -->"


def _slack_setting(value: str) -> tuple[str, dict]:
    """``off`` (no slack term) or a tension threshold in m/s², at the registered weight; ``@M`` sets the
    collision margin (e.g. ``0@0.075``; default the registered one)."""
    tension, _, margin = value.partition("@")
    options = {"slack_weight": 0.0} if tension == "off" else {"slack_tension": float(tension)}
    if margin:
        options["margin"] = float(margin)
    return value, options


def oracle_outcomes(registry, model, dyn: SymbolicDynamics, seed: int, cost_options: dict | None = None) -> list[tuple]:
    """MPPI (K = 1000, T = 40, nominal ρ, no GP, β = 0) on the *true* cart-pole state of the env, over the 10
    test tasks: ``(goal, outcome, steps)`` per task. ``cost_options``: keyword arguments of the task cost
    (``margin``, ``slack_weight``, ``slack_tension``; None: the registered cost)."""
    from lvspc_core.config import MPPIConfig
    from lvspc_core.control.mppi import MPPI
    from lvspc_tether.costs import CartpoleTetherCost
    from lvspc_tether.tasks import Task

    torch.set_num_threads(1)  # at high load, 2 intra-op threads on 2 busy cores were ~20x slower than 1
    rho = torch.as_tensor(model.nominal_parameters, dtype=torch.float32)
    env = registry.env("tether").factory()
    spec = registry.cost("tether", "cartpole")
    rows = []
    for i, task in enumerate(env.test_tasks()):
        mppi = MPPI(lambda z, u: dyn(z, u, rho), model.control_lower, model.control_upper, MPPIConfig(temperature=spec.temperature),
                    torch.Generator().manual_seed(seed + i), "cpu", torch.float32)
        if cost_options is None:
            cost = spec.factory(task, torch.device("cpu"), torch.float32)
        else:
            cost = CartpoleTetherCost(Task.from_dict(task), "cpu", torch.float32, **cost_options)
        _, info = env.reset(seed=seed + 100 + i, options={"task": task})
        for t in range(env.max_steps):
            u = mppi.command(torch.as_tensor(cartpole_state(info), dtype=torch.float32), cost, 0.0).numpy()
            _, _, terminated, truncated, info = env.step(u)
            if terminated or truncated:
                break
        outcome = "goal" if info["goal_reached"] else (info["failure_reason"] or "time limit")
        rows.append((task["goal"], outcome, t + 1))
    env.close()
    return rows


def oracle_mppi(registry, model, dyn: SymbolicDynamics, seed: int) -> str:
    """Time-limit check: true-state MPPI with the registered cost. What a good controller can do in MAX_STEPS."""
    from lvspc_tether.geometry import MAX_STEPS

    start = time.perf_counter()
    rows = oracle_outcomes(registry, model, dyn, seed)
    wins = [steps for _, outcome, steps in rows if outcome == "goal"]
    lines = [
        f"True-state MPPI (`--mppi`; K = 1000, T = 40, nominal ρ, β = 0, seed {seed}): "
        f"**{len(wins)}/{len(rows)}** test tasks reached"
        + (f", in {min(wins)}–{max(wins)} steps (median {int(np.median(wins))}) of the {MAX_STEPS} allowed" if wins else "")
        + f"; {time.perf_counter() - start:.0f} s in all.",
        "",
        "| goal | outcome | steps |",
        "|---|---|---|",
        *[f"| {goal} | {outcome} | {steps} |" for goal, outcome, steps in rows],
    ]
    return "\n".join(lines)


def cost_study(registry, model, dyn: SymbolicDynamics, header: str, settings: list[tuple[str, dict]], seeds: list[int]) -> str:
    """True-state MPPI success per task-cost setting (``(label, cost keyword arguments)``; the env's touch test
    is fixed)."""
    start = time.perf_counter()
    lines = [
        f"True-state MPPI (K = 1000, T = 40, nominal ρ, β = 0) on the 10 test tasks, per task-cost setting; "
        f"seeds {seeds[0]}–{seeds[-1]}:",
        "",
        f"| {header} | " + " | ".join(f"seed {s}" for s in seeds) + " | total | tether touches |",
        "|---:|" + "---:|" * len(seeds) + "---:|---:|",
    ]
    for label, options in settings:
        per_seed = [oracle_outcomes(registry, model, dyn, s, options) for s in seeds]
        wins = [sum(outcome == "goal" for _, outcome, _ in rows) for rows in per_seed]
        touches = sum(outcome == "tether_collision" for rows in per_seed for _, outcome, _ in rows)
        total = sum(len(rows) for rows in per_seed)
        lines.append(f"| {label} | " + " | ".join(f"{w}/10" for w in wins) + f" | {sum(wins)}/{total} | {touches} |")
        print(lines[-1], flush=True)
    lines += ["", f"{time.perf_counter() - start:.0f} s in all."]
    return "\n".join(lines)


def _replace_block(text: str, begin: str, end: str, block: str) -> str:
    if begin not in text:
        text += f"\n{begin}\n{end}\n"
    return re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: f"{begin}\n{block}\n{end}", text, flags=re.S)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    p.add_argument("--mppi", action="store_true", help="also run true-state MPPI on the 10 test tasks (~2 min)")
    p.add_argument("--margins", help="only the collision-margin study (no slack term): comma-separated margins (m), e.g. 0,0.1")
    p.add_argument("--slack", help="only the slack-term study: comma-separated tension thresholds (m/s²) or off, each with an optional @margin, e.g. off,0,0@0.075")
    p.add_argument("--stop", help="only the end-stop study: comma-separated weights of the task cost's end_stop term, e.g. 0,10")
    p.add_argument("--margin-seeds", default="0-3", help="MPPI seeds of the cost studies (--margins, --slack, --stop), as A-B")
    args = p.parse_args(argv)

    registry = load_plugins(strict=True)
    model = registry.model("cartpole")
    env_spec = registry.env("tether")
    renderer = registry.renderer_for("cartpole", "tether").factory()
    dyn = SymbolicDynamics.from_model(model)
    studies = {
        "margins": ("margin (m)", MARGIN_BEGIN, MARGIN_END, lambda m: (f"{float(m):g}", {"margin": float(m), "slack_weight": 0.0})),
        "slack": ("slack tension (m/s²) @ margin (m)", SLACK_BEGIN, SLACK_END, _slack_setting),
        "stop": ("end-stop weight", STOP_BEGIN, STOP_END, lambda w: (f"{float(w):g}", {"stop_weight": float(w)})),
    }
    for name, (header, begin, end, setting) in studies.items():
        values = getattr(args, name)
        if not values:
            continue
        first, last = (int(v) for v in args.margin_seeds.split("-"))
        block = cost_study(registry, model, dyn, header, [setting(v) for v in values.split(",")], list(range(first, last + 1)))
        block += f"\n\nCommand: `./dev python benchmarks/tether_pairing.py --{name}={values} --margin-seeds {args.margin_seeds}`"
        print(block)
        if not args.no_write:
            DOC.write_text(_replace_block(DOC.read_text(), begin, end, block))
        return 0
    taut_fraction = 0.97

    start = time.perf_counter()
    data = collect(env_spec.factory, args.episodes, args.steps, args.seed)
    t_collect = time.perf_counter() - start
    half = args.episodes // 2
    train = Episodes(*(getattr(data, f)[:half] for f in ("z", "mass", "extension", "u", "frames")))
    test = Episodes(*(getattr(data, f)[half:] for f in ("z", "mass", "extension", "u", "frames")))

    nominal = model.nominal_parameters
    fitted = fit_rho(dyn, train, nominal, model.parameter_bounds, taut_fraction)
    results = {"nominal ρ": errors(dyn, test, nominal, taut_fraction), "fitted ρ": errors(dyn, test, fitted, taut_fraction)}
    elapsed = time.perf_counter() - start
    slack_share = float((test.extension < taut_fraction).mean())

    names = [q.name for q in model.parameters]
    lines = [
        f"Command: `./dev python benchmarks/tether_pairing.py --episodes {args.episodes} --steps {args.steps} --seed {args.seed}"
        f"{' --mppi' if args.mppi else ''}`  ",
        f"Machine: {platform.machine()} {platform.processor() or ''}, {platform.system()}, Python {platform.python_version()}, "
        f"torch {torch.__version__} (shared 2-core machine under load; errors do not depend on load, times do).  ",
        f"Data: {args.episodes} episodes × {args.steps} steps (in turn: smooth random, jerky random, energy-pumping forces), "
        f"train = first {half} episodes, test = the other {args.episodes - half}; "
        f"{slack_share * 100:.0f}% of test steps slack. Collection {t_collect:.1f} s, total {elapsed:.1f} s.  ",
        f"ρ = [{', '.join(names)}]: nominal {np.round(nominal, 3).tolist()}, fitted on taut 10-step train windows "
        f"{np.round(fitted, 3).tolist()}.",
        "",
        "Mass-position error of the cart-pole prediction on the test episodes (cm):",
        "",
        "| ρ | horizon | window | mean | median | 90th pct | windows | diverged |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, res in results.items():
        for h in HORIZONS:
            for kind in ("taut", "slack", "at a stop"):
                lines.append(f"| {label} | {h} | {kind} | {summary(res[h][kind])} |")
    block = "\n".join(lines)
    print(block)

    if not args.no_write:
        IMG.mkdir(parents=True, exist_ok=True)
        plot(results, IMG / "tether_pairing.png")
        frames_figure(data, renderer, IMG / "tether_frames.png", args.seed)
        text = _replace_block(DOC.read_text() if DOC.exists() else "# Tether\n", BEGIN, END, block)
        DOC.write_text(text)
        print(f"wrote {DOC.relative_to(ROOT)}, docs/img/tether_pairing.png, docs/img/tether_frames.png", file=sys.stderr)
    if args.mppi:
        mppi_block = oracle_mppi(registry, model, dyn, args.seed)
        print(mppi_block)
        if not args.no_write:
            DOC.write_text(_replace_block(DOC.read_text(), MPPI_BEGIN, MPPI_END, mppi_block))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
