"""What a toy run records of how it ran: its configuration; an env's own time limit is a time limit; the λ MPPI used."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core import hookimpl
from lvspc_core.contracts.registry import Provider, load_plugins
from lvspc_core.contracts.specs import TaskCostSpec
from lvspc_core.control.mppi import MPPI
from lvspc_core.harness import runner
from lvspc_core.harness.results import RunDirectory
from lvspc_core.testing.toys import ToyPlugin, ToyTrackEnv, toy_cost_spec


def test_env_truncation_is_reported_as_a_time_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.set_num_threads(1)
    monkeypatch.setattr(ToyTrackEnv, "max_steps", 2)  # the env truncates long before the run's max_steps (12)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp")
    runner.run(config, tmp_path / "run", toy_registry(), progress=False)
    [episode] = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert episode["steps"] == 2 and not episode["success"]
    assert episode["failure_reason"] == "time limit"
    assert RunDirectory(tmp_path / "run").load_config() == config


class _CoolCostPlugin(ToyPlugin):
    """The toy pair, with a task cost whose author set MPPI's λ to 0.25."""

    @hookimpl
    def lvspc_register_costs(self) -> list[TaskCostSpec]:
        return [dataclasses.replace(toy_cost_spec(), temperature=0.25)]


@pytest.mark.parametrize(("configured", "used"), [(None, 0.25), (0.5, 0.5)])
def test_mppi_uses_the_task_costs_temperature_unless_the_config_sets_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, configured: float | None, used: float
) -> None:
    torch.set_num_threads(1)
    seen: set[float] = set()
    weights = MPPI.weights

    def recording(costs: torch.Tensor, temperature: float) -> torch.Tensor:
        seen.add(temperature)
        return weights(costs, temperature)

    monkeypatch.setattr(MPPI, "weights", staticmethod(recording))
    registry = load_plugins(strict=True, entry_points=[], extra=[(_CoolCostPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy"))])
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp", **{"mppi.temperature": configured})
    summary = runner.run(config, tmp_path / "run", registry, progress=False)
    assert seen == {used} and summary["mppi_temperature"] == used
    assert json.loads((tmp_path / "run" / "config.json").read_text())["mppi"]["temperature"] == configured
