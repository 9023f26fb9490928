"""Each variant learns what its row in lvspc_core.variants says, and hands the GP to the stages it names."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from _toy_run import read_lines, toy_config, toy_registry
from lvspc_core import algorithm
from lvspc_core.config import ConfigError
from lvspc_core.harness import runner
from lvspc_core.testing.toys import TOY_MODEL
from lvspc_core.variants import VARIANT_NAMES, VARIANTS


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")  # one toy ensemble for every variant


@pytest.mark.parametrize("name", VARIANT_NAMES)
def test_variant_learns_what_it_declares(tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    torch.set_num_threads(1)
    variant = VARIANTS[name]
    seen: dict[str, list[Any]] = {"filter": [], "mppi": []}
    gpukf, mppi = algorithm.GPUKF, algorithm.MPPI

    def filter_spy(*args: Any, transition: Any = None, **kwargs: Any) -> Any:
        seen["filter"].append(transition)
        return gpukf(*args, transition=transition, **kwargs)

    def mppi_spy(*args: Any, transition: Any = None, **kwargs: Any) -> Any:
        seen["mppi"].append(transition)
        return mppi(*args, transition=transition, **kwargs)

    monkeypatch.setattr(algorithm, "GPUKF", filter_spy)
    monkeypatch.setattr(algorithm, "MPPI", mppi_spy)
    config = toy_config(cache, variant=name, episodes=2, eval_tasks=1)
    registry = toy_registry()
    runner.run(config, tmp_path / "run", registry, progress=False)
    metrics = read_lines(tmp_path / "run" / "metrics.jsonl")

    # The first rollout has nothing learned yet; the last one uses the GP wherever the variant says.
    assert seen["filter"][0] is None and seen["mppi"][0] is None
    assert (seen["filter"][-1] is not None) == (variant.learns_gp and variant.gp_in_filter)
    assert (seen["mppi"][-1] is not None) == (variant.learns_gp and variant.gp_in_control)
    assert all(("gp" in m) == variant.learns_gp for m in metrics)
    if variant.learns_gp:
        gp = next(t for t in seen["filter"] + seen["mppi"] if t is not None)
        assert gp.free_mean == variant.free_mean
    assert all(("sysid" in m) == variant.identify_parameters for m in metrics)
    if not variant.identify_parameters:
        nominal = registry.model(TOY_MODEL).nominal_parameters
        assert all(np.array_equal(m["rho"], nominal) for m in metrics)


def test_unknown_variant_names_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nominal"):
        toy_config(tmp_path, variant="no-such-variant")
