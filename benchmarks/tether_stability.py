"""How often the tethered mass's MuJoCo integration diverges under violent driving, per timestep.

    ./dev python -m benchmarks.tether_stability [--episodes 3000] [--timesteps 0.0025 0.00125] [--write]

Each episode starts the chain hanging (a small random bend) over a random cart position and pushes with full
force one way or the other, switching after 1–24 control steps, for the env's 100 steps: the cart slams into
its stops and the chain whips, the motion that made MuJoCo diverge. Simulated directly on the env's model (no
rendering, no task events: only the physics differs between timesteps). Reported per timestep: diverged
episodes (``mjWARN_BADQACC`` or a non-finite state, as the env checks) and the fastest hinge speed of the
episodes that stayed finite (a numerically healthy whip stays below a few hundred rad/s). ``--write`` records
the section "Timestep and stability" in docs/tether.md.
"""

from __future__ import annotations

import argparse
import os

import mujoco
import numpy as np

from benchmarks._report import parse_args, publish
from lvspc_tether import geometry as g
from lvspc_tether import mjcf
from lvspc_tether.env import diverged


def slam_episodes(timestep: float, episodes: int, seed: int) -> tuple[int, np.ndarray]:
    """(diverged episodes, the fastest hinge speed of each finite one) over ``episodes`` bang-bang episodes."""
    model = mjcf.build_model(timestep)
    data = mujoco.MjData(model)
    substeps = round(g.CONTROL_DT / timestep)
    rng = np.random.default_rng(seed)
    failures, fastest = 0, []
    for _ in range(episodes):
        mujoco.mj_resetData(model, data)
        data.qpos[0] = rng.uniform(-1.0, 1.0)
        data.qpos[1:] = rng.normal(0.0, g.INIT_ANGLE_STD, g.N_LINKS)
        hold, peak = 0, 0.0
        for _ in range(g.MAX_STEPS):
            if hold == 0:
                data.ctrl[0], hold = float(rng.choice([-1.0, 1.0])), int(rng.integers(1, 25))
            hold -= 1
            for _ in range(substeps):
                mujoco.mj_step(model, data)
            if diverged(data):
                failures += 1
                break
            peak = max(peak, float(np.abs(data.qvel[1:]).max()))
        else:
            fastest.append(peak)
    return failures, np.asarray(fastest)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--timesteps", type=float, nargs="+", default=[g.TIMESTEP_V1, g.TIMESTEP])
    args = parse_args(parser, threads=1)
    load_before = os.getloadavg()[0]
    lines = [
        f"Bang-bang episodes ({args.episodes} per timestep, {g.MAX_STEPS} control steps of {g.CONTROL_DT} s, seed {args.seed}):",
        "",
        "| timestep | env versions | diverged episodes | fastest hinge of the finite ones, median / 99th percentile / max (rad/s) |",
        "|---|---|---:|---:|",
    ]
    for timestep in args.timesteps:
        failures, fastest = slam_episodes(timestep, args.episodes, args.seed)
        versions = {g.TIMESTEP: "tether-v2, tether_heavy-v1, tether_runon-v1", g.TIMESTEP_V1: "tether-v1, tether_heavy-v0, tether_runon-v0"}
        p50, p99, top = np.percentile(fastest, [50, 99, 100]) if fastest.size else (float("nan"),) * 3
        lines.append(
            f"| {timestep * 1e3:g} ms | {versions.get(timestep, '—')} | {failures} of {args.episodes} | {p50:.0f} / {p99:.0f} / {top:.0f} |"
        )
    publish("Timestep and stability", lines, "tether.md", load_before, args.write)


if __name__ == "__main__":
    main()
