"""One recorded episode as a GIF: what the controller saw, believed and planned (the paper's Figure 2 b–c).

Reads the file a run records for an episode (``record_episodes``; episode 7's is ``episodes/episode-0007.npz``)
and draws, per step, the observation, the ensemble's μʸ ± σʸ over time with the GP-UKF belief and the MPPI plan for the next steps,
and a world-frame panel for observed coordinates that come as x/y pairs, with σ ellipses and the planned path.
"""

from __future__ import annotations

import io
import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lvspc_core.harness.results import atomic_write_bytes


def position_pairs(names: Sequence[str]) -> list[tuple[int, int]]:
    """Index pairs (i, j) of names equal but for one token, ``x`` in names[i] and ``y`` in names[j]."""
    tokens = [re.split(r"[_\W]+", n) for n in names]
    pairs = []
    for i, a in enumerate(tokens):
        for j, b in enumerate(tokens):
            if i == j or len(a) != len(b):
                continue
            diff = [t for t in range(len(a)) if a[t] != b[t]]
            if len(diff) == 1 and a[diff[0]].lower() == "x" and b[diff[0]].lower() == "y":
                pairs.append((i, j))
    return pairs


def _display_image(image: np.ndarray) -> tuple[np.ndarray, str | None]:
    """[C, H, W] in [0, 1] → something imshow shows: gray for 1 channel, RGB from the first 3, else channel 0."""
    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 2:
        return np.clip(image, 0, 1), "gray"
    if image.shape[0] >= 3:
        return np.clip(np.moveaxis(image[:3], 0, -1), 0, 1), None
    return np.clip(image[0], 0, 1), "gray"


def _limits(values: np.ndarray, pad: float = 0.1) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return (-1.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    span = max(hi - lo, 1e-3)
    return lo - pad * span, hi + pad * span


def render_episode_video(npz: Path, out: Path, fps: float = 10.0, stride: int = 1, dpi: int = 80) -> Path:
    """One recorded episode as a GIF: observation, μʸ ± σʸ, belief and MPPI plan, world-frame x/y panel.

    The world panel and the time series draw the plan's predicted states (``plan [T, H+1, n]``, the first
    row being the current belief) for the observed coordinates; the goal is drawn when the task gives a
    2-D ``goal`` (with ``radius`` when given).
    """
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Ellipse

    with np.load(npz, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["meta"]))
    images, mu, sigma = arrays["image"], arrays["mu_y"], arrays["sigma_y"]
    belief = arrays.get("belief")
    plan = arrays.get("plan")
    steps, m = mu.shape
    names = list(meta.get("state_names", [f"y{i}" for i in range(m)]))[:m]
    pairs = position_pairs(names)
    task = meta.get("task") or {}
    goal = task.get("goal")
    goal2 = np.asarray(goal, dtype=float) if isinstance(goal, list) and len(goal) == 2 else None
    goal_y = np.asarray(goal, dtype=float) if isinstance(goal, list) and len(goal) == m else None
    horizon = plan.shape[1] - 1 if plan is not None else 0
    from matplotlib.lines import Line2D

    legend = [
        Line2D([], [], color="tab:red", label="μʸ ± σʸ (ensemble)"),
        Line2D([], [], color="tab:purple", ls=":", label="belief (GP-UKF)"),
        Line2D([], [], color="tab:green", ls="--", label=f"MPPI plan ({horizon} steps)"),
    ]

    columns = 2 + (1 if pairs else 0)
    fig = plt.figure(figsize=(3.2 * columns, 3.4), dpi=dpi)
    grid = fig.add_gridspec(m, columns)
    t_axis = np.arange(steps)
    series_limits = [
        _limits(np.concatenate([mu[:, i] - sigma[:, i], mu[:, i] + sigma[:, i]] + ([plan[:, :, i].ravel()] if plan is not None else []) + ([goal_y[i : i + 1]] if goal_y is not None else [])))
        for i in range(m)
    ]
    world_limits = None
    if pairs:
        xs = np.concatenate([mu[:, i] for i, _ in pairs] + ([plan[:, :, i].ravel() for i, _ in pairs] if plan is not None else []))
        ys = np.concatenate([mu[:, j] for _, j in pairs] + ([plan[:, :, j].ravel() for _, j in pairs] if plan is not None else []))
        if goal2 is not None:
            xs, ys = np.append(xs, goal2[0]), np.append(ys, goal2[1])
        (x0, x1), (y0, y1) = _limits(xs), _limits(ys)
        half = max(x1 - x0, y1 - y0) / 2  # a square view, so circles stay circles
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        world_limits = ((cx - half, cx + half), (cy - half, cy + half))
    frames = []
    outcome = "success" if meta.get("success") else f"failed: {meta.get('failure_reason')}"
    for t in range(0, steps, max(1, stride)):
        fig.clear()
        ax = fig.add_subplot(grid[:, 0])
        shown, cmap = _display_image(images[t])
        ax.imshow(shown, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"observation, step {t + 1}/{steps}", fontsize=8)
        ax.set_axis_off()
        if pairs and world_limits is not None:
            ax = fig.add_subplot(grid[:, 1])
            if goal2 is not None:
                radius = float(task.get("radius", 0.0)) or 0.02 * (world_limits[0][1] - world_limits[0][0])
                ax.add_patch(Circle(tuple(goal2), radius, color="gold", alpha=0.6, label="goal"))
            for n_pair, (i, j) in enumerate(pairs):
                ax.plot(mu[: t + 1, i], mu[: t + 1, j], color="tab:red", alpha=0.3, lw=1)
                ax.add_patch(Ellipse((mu[t, i], mu[t, j]), 2 * sigma[t, i], 2 * sigma[t, j], fill=False, color="tab:red", lw=1.5))
                ax.plot(mu[t, i], mu[t, j], "o", color="tab:red", ms=3, label="μʸ ± σʸ" if n_pair == 0 else None)
                if belief is not None:
                    ax.plot(belief[t, i], belief[t, j], "x", color="tab:purple", ms=5, label="GP-UKF belief" if n_pair == 0 else None)
                if plan is not None and np.isfinite(plan[t]).all():
                    ax.plot(plan[t, :, i], plan[t, :, j], color="tab:green", lw=1.5, label=f"MPPI plan ({horizon} steps)" if n_pair == 0 else None)
            ax.set_xlim(*world_limits[0])
            ax.set_ylim(*world_limits[1])
            ax.set_aspect("equal", adjustable="box")
            ax.set_title("world frame", fontsize=8)
            ax.tick_params(labelsize=6)
            ax.legend(fontsize=5, loc="lower left", framealpha=0.5)
        for i in range(m):
            ax = fig.add_subplot(grid[i, columns - 1])
            ax.fill_between(t_axis[: t + 1], mu[: t + 1, i] - sigma[: t + 1, i], mu[: t + 1, i] + sigma[: t + 1, i], color="tab:red", alpha=0.25, lw=0)
            ax.plot(t_axis[: t + 1], mu[: t + 1, i], color="tab:red", lw=1)
            if belief is not None:
                ax.plot(t_axis[: t + 1], belief[: t + 1, i], color="tab:purple", lw=1, ls=":")
            if plan is not None and np.isfinite(plan[t]).all():
                ax.plot(t + np.arange(horizon + 1), plan[t, :, i], color="tab:green", lw=1, ls="--")
            if goal_y is not None:
                ax.axhline(goal_y[i], color="gold", lw=1.5, ls=":", label="goal")
            if i == 0:
                ax.legend(handles=legend, fontsize=5, loc="upper left", framealpha=0.5)
            ax.set_xlim(0, steps + horizon)
            ax.set_ylim(*series_limits[i])
            ax.set_ylabel(names[i], fontsize=6)
            ax.tick_params(labelsize=6)
            if i < m - 1:
                ax.set_xticklabels([])
        fig.suptitle(f"{meta.get('model')}/{meta.get('env')} {meta.get('variant')} seed {meta.get('seed')}, episode {meta.get('episode')} ({outcome})", fontsize=8)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    buffer = io.BytesIO()
    iio.imwrite(buffer, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    atomic_write_bytes(out, buffer.getvalue())
    return out
