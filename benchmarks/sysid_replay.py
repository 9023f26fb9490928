"""Replay system identification on finished runs' data D, episode by episode, under two null hypotheses.

The runner tests each fit against the *current* ρ (``identify(..., rho_init=current)``), so one accepted fit
moves the null for every later test. This replays the same fits on the stored D of each run (episodes 1..k
for k = 1..K, the run's own SysIdConfig) twice: with the runner's rule, and with the model's nominal ρ as
the null of every test. If a drift of ρ were a chance acceptance that later data do not support, the second
rule would return to nominal; if D keeps preferring the drifted ρ, both end near it. Prints one line per
run; ``--write`` records the table as the "System identification replay" section of docs/results/tether.md.

    ./dev python benchmarks/sysid_replay.py /work/runs/tether_e24/{full,no-gp}/seed-{0,1,2} --write
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402

from lvspc_core.config import RunConfig  # noqa: E402
from lvspc_core.learning.sysid import identify  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.results import RunDirectory  # noqa: E402
from lvspc_core.trajectory import Trajectory  # noqa: E402


def replay(model, data: list[Trajectory], config: RunConfig, null: str) -> tuple[np.ndarray, list[int], str]:
    """Final ρ, the episodes whose fit the test accepted (ρ ≠ that test's null), refitting after every
    episode as the runner does, and the windows the last fit dropped for their σʸ."""
    nominal = np.asarray(model.nominal_parameters, dtype=np.float64)
    rho, accepted, dropped = nominal.copy(), [], ""
    for k in range(1, len(data) + 1):
        usable = [t for t in data[:k] if len(t) > config.sysid.window]
        if not usable:
            continue
        start = rho if null == "current" else nominal
        result = identify(model, usable, config.sysid, start)
        new = np.asarray(result.rho)
        if not np.allclose(new, start):
            accepted.append(k)
        rho = new
        dropped = f"{result.windows_dropped} of {result.windows_total}"
    return rho, accepted, dropped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories (state.pt holds D)")
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    registry = load_plugins(strict=True)
    rows = []
    for run in args.runs:
        config = RunDirectory(run).load_config()
        model = registry.pairing(config.model, config.env).model
        data = [Trajectory.from_dict(t) for t in torch.load(run / "state.pt", weights_only=False)["data"]]
        cells = []
        for null in ("current", "nominal"):
            rho, accepted, dropped = replay(model, data, config, null)
            cells.append(f"{np.array2string(rho, precision=3)} | {', '.join(map(str, accepted)) or 'none'}")
            print(f"{run} null={null}: ρ {rho}, fits accepted after episodes {accepted}", file=sys.stderr)
        rows.append(f"| `{run}` | {len(data)} | {dropped} | " + " | ".join(cells) + " |")
    names = ", ".join(p.name for p in model.parameters)
    lines = [
        f"ρ = [{names}] after replaying each run's fits on its own D (nominal {model.nominal_parameters.tolist()}):",
        "",
        "| run | episodes | windows dropped (σʸ > α) | final ρ, null = current ρ (the runner) | fit accepted after episode "
        "| final ρ, null = nominal ρ | fit accepted after episode |",
        "|---|---:|---:|---|---|---|---|",
        *rows,
    ]
    publish("System identification replay", lines, "results/tether.md", load, args.write)


if __name__ == "__main__":
    main()
