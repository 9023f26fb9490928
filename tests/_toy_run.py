"""Tiny end-to-end runs on the toy plugin, shared by the sweep / resume / report / reliability tests.

Importable by name (``_toy_run:toy_registry``) so that spawned sweep workers and subprocess drivers can
build the same in-process registry the tests use.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from lvspc_core.config import RunConfig, resolve_config
from lvspc_core.plugins import Provider, Registry, load_plugins
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL, ToyPlugin

TESTS_DIR = Path(__file__).resolve().parent
REGISTRY_FACTORY = "_toy_run:toy_registry"

#: Smaller than the smoke preset: a few seconds per run on a loaded 2-core machine.
TOY_RUN: dict[str, Any] = {
    "model": TOY_MODEL,
    "env": TOY_ENV,
    "device": "cpu",
    "dtype": "float32",
    "episodes": 3,
    "eval_every": 2,
    "eval_tasks": 2,
    "max_steps": 12,
    "beta_ramp_episodes": 2,
    "perception.trajectories": 30,
    "perception.steps": 8,
    "perception.members": 2,
    "perception.epochs": 1,
    "mppi.samples": 32,
    "mppi.horizon": 6,
    "sysid.window": 4,
    "sysid.max_iterations": 10,
    "gp.inducing_points": 8,
    "gp.iterations": 5,
    "gp.window": 6,
    "gp.observation_samples": 1,
}


def toy_registry() -> Registry:
    return load_plugins(strict=True, entry_points=[], extra=[(ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy"))])


def toy_config(cache_dir: Path, **overrides: Any) -> RunConfig:
    return resolve_config(preset="smoke", overrides={**TOY_RUN, "cache_dir": str(cache_dir), **overrides})


def main(argv: list[str]) -> int:
    """``python _toy_run.py OUT CACHE [--resume]``: one toy run (the SIGKILL test's driver)."""
    from lvspc_core.runner import run

    out, cache = Path(argv[0]), Path(argv[1])
    resume = "--resume" in argv
    extra = {}
    for arg in argv[2:]:
        if arg.startswith("--episodes="):
            extra["episodes"] = int(arg.split("=", 1)[1])
    run(toy_config(cache, **extra), out, toy_registry(), resume=resume, progress=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


def read_lines(path: Path) -> list[dict[str, Any]]:
    import json

    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
