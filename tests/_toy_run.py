"""Tiny end-to-end runs on the toy plugin, shared by the sweep / resume / report / reliability tests.

Importable by name (``_toy_run:toy_registry``) so that spawned sweep workers and subprocess drivers can
build the same in-process registry the tests use.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

from lvspc_core.config import RunConfig, resolve_config
from lvspc_core.contracts.registry import Provider, Registry, load_plugins
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL, ToyPlugin, ToySpringPlugin

TESTS_DIR = Path(__file__).resolve().parent
REGISTRY_FACTORY = "_toy_run:toy_registry"

#: Smaller than the smoke preset, so that a run takes seconds and the sweep, resume and report tests stay fast.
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


#: The grid of ``python _toy_run.py --sweep``, the driver the sweep-kill tests stop mid-run.
SWEEP_DRIVER_SPEC: dict[str, Any] = {"variants": ["no-gp"], "seeds": "0-1", "run": {"episodes": 3}}


def toy_registry() -> Registry:
    return load_plugins(strict=True, entry_points=[], extra=[(ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy"))])


def two_model_registry() -> Registry:
    """The toy env with its right simple model (``toy_integrator``) and a wrong one (``toy_spring``)."""
    return load_plugins(
        strict=True,
        entry_points=[],
        extra=[
            (ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy")),
            (ToySpringPlugin(), Provider("spring", "lvspc-toy-spring", "0.0", "spring")),
        ],
    )


def toy_config(cache_dir: Path, **overrides: Any) -> RunConfig:
    return resolve_config(preset="smoke", overrides={**TOY_RUN, "cache_dir": str(cache_dir), **overrides})


def toy_sweep_spec(cache: Path, **kwargs: Any) -> Any:
    """A sweep of toy runs (``run`` values on top of :data:`TOY_RUN`; other keywords go to the spec)."""
    from lvspc_core.harness.sweep import make_spec

    run_values = {k: v for k, v in TOY_RUN.items() if k not in ("model", "env")}
    run_values.update({"episodes": 2, "eval_tasks": 1, "cache_dir": str(cache)})
    run_values.update(kwargs.pop("run", {}))
    return make_spec(model=TOY_MODEL, env=TOY_ENV, preset="smoke", run=run_values, **kwargs)


def main(argv: list[str]) -> int:
    """``python _toy_run.py OUT CACHE [--resume] [--episodes=N] [--record=K]``: one toy run (the SIGKILL test's driver);
    ``python _toy_run.py --sweep OUT CACHE``: a 2-run toy sweep on the local pool (the sweep-kill driver)."""
    from lvspc_core.harness.runner import run

    if argv[0] == "--sweep":
        from lvspc_core.harness.sweep import run_sweep

        spec = toy_sweep_spec(Path(argv[2]), **copy.deepcopy(SWEEP_DRIVER_SPEC))
        run_sweep(spec, Path(argv[1]), registry_factory=REGISTRY_FACTORY)
        return 0
    out, cache = Path(argv[0]), Path(argv[1])
    resume = "--resume" in argv
    extra = {}
    for arg in argv[2:]:
        if arg.startswith("--episodes="):
            extra["episodes"] = int(arg.split("=", 1)[1])
        if arg.startswith("--record="):
            extra["record_episodes"] = [int(arg.split("=", 1)[1])]
    run(toy_config(cache, **extra), out, toy_registry(), resume=resume, progress=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


def read_lines(path: Path) -> list[dict[str, Any]]:
    import json

    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
