"""Choosing a task cost per run: ``--cost NAME`` (config ``cost``), recorded in the run folder, kept on resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from _toy_run import toy_config, toy_sweep_spec

from lvspc_core.cli import main
from lvspc_core.contracts.hookspecs import hookimpl
from lvspc_core.contracts.registry import Provider, load_plugins
from lvspc_core.contracts.specs import TaskCostSpec, TaskTerms
from lvspc_core.harness import runner
from lvspc_core.harness.runner import RunError
from lvspc_core.harness.sweep import plan
from lvspc_core.testing.toys import ToyPlugin, ToyTrackCost, toy_cost_spec


class EveryStepCost(ToyTrackCost):
    """The toy's distance at every step, reached or not (no goal memory)."""

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={}, ungated={"goal": (z[..., 0] - self.goal).abs()})


class TwoCosts(ToyPlugin):
    """The toy pair with a second cost, ``toy_every_step``."""

    @hookimpl
    def lvspc_register_costs(self) -> list[TaskCostSpec]:
        return [toy_cost_spec(), dataclasses.replace(toy_cost_spec(), name="toy_every_step", factory=EveryStepCost)]


def _registry(plugin: object):
    return load_plugins(strict=True, entry_points=[], extra=[(plugin, Provider("toy", "lvspc-toy", "0.0", "toy"))])


def _recorded(run: Path) -> tuple[str, str | None]:
    plugins = json.loads((run / "plugins.json").read_text())
    return plugins["cost"], json.loads((run / "config.json").read_text())["cost"]


def test_a_run_records_the_cost_it_chose_and_a_resume_keeps_it(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp", cost="toy_every_step")
    runner.run(config, tmp_path / "run", _registry(TwoCosts()), progress=False)
    assert _recorded(tmp_path / "run") == ("toy_track-v0/toy_every_step", "toy_every_step")
    runner.run(config, tmp_path / "run", _registry(TwoCosts()), resume=True, progress=False, resume_overrides={"episodes": 2})
    assert _recorded(tmp_path / "run") == ("toy_track-v0/toy_every_step", "toy_every_step")
    assert len((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()) == 2


def test_without_a_choice_a_run_plans_with_the_models_own_cost(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp")
    runner.run(config, tmp_path / "run", _registry(TwoCosts()), progress=False)
    assert _recorded(tmp_path / "run") == ("toy_track-v0/toy_integrator", None)


def test_a_resume_refuses_when_the_recorded_cost_is_gone(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp", cost="toy_every_step")
    runner.run(config, tmp_path / "run", _registry(TwoCosts()), progress=False)
    before = (tmp_path / "run" / "metrics.jsonl").read_bytes()
    with pytest.raises(Exception, match="no cost named 'toy_track/toy_every_step' .*its costs: toy_integrator"):
        runner.run(config, tmp_path / "run", _registry(ToyPlugin()), resume=True, progress=False, resume_overrides={"episodes": 2})
    assert (tmp_path / "run" / "metrics.jsonl").read_bytes() == before  # nothing lost


def test_a_resume_refuses_a_cost_id_that_now_resolves_differently(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp")
    runner.run(config, tmp_path / "run", _registry(TwoCosts()), progress=False)
    plugins = tmp_path / "run" / "plugins.json"
    plugins.write_text(json.dumps({**json.loads(plugins.read_text()), "cost": "toy_track-v0/toy_every_step"}))
    with pytest.raises(RunError, match="planned with cost toy_track-v0/toy_every_step, but .* resolves to toy_track-v0/toy_integrator"):
        runner.run(config, tmp_path / "run", _registry(TwoCosts()), resume=True, progress=False, resume_overrides={"episodes": 2})


def test_the_cli_refuses_an_unknown_cost_in_one_line_listing_the_available_ones(capsys) -> None:
    assert main(["run", "--model", "cartpole", "--env", "tether", "--cost", "cartpole_papr", "--preset", "smoke"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "no cost named 'tether/cartpole_papr' is installed for env tether-v2 and model 'cartpole'" in err
    assert "its costs: cartpole, cartpole_paper (choose one with --cost NAME)" in err


def test_lvspc_plugins_lists_the_versioned_costs(capsys) -> None:
    assert main(["plugins", "--json"]) == 0
    costs = {c["name"] for c in json.loads(capsys.readouterr().out)["components"] if c["kind"] == "cost"}
    assert {"tether-v2/cartpole", "tether-v2/cartpole_paper", "tether-v1/cartpole_paper", "rope-v0/rigid_link_paper"} <= costs


def test_a_sweep_passes_the_cost_to_every_lvspc_run(tmp_path: Path) -> None:
    spec = toy_sweep_spec(tmp_path / "cache", run={"cost": "toy_every_step"}, variants=["full", "no-gp"], seeds="0-1")
    assert {r.config.cost for r in plan(spec, tmp_path / "sweep")} == {"toy_every_step"}
