"""Online switching between simple models (lvspc_core/switching.py): the most confident ensemble decides, the
plan survives a switch, every model learns from every step, and a switching run records and resumes."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from _toy_run import read_lines, toy_config, two_model_registry
from lvspc_core.algorithm import Controller, EpisodeFailure
from lvspc_core.config import ConfigError, resolve_config
from lvspc_core.contracts.specs import Pairing
from lvspc_core.control.mppi import MPPI
from lvspc_core.diagnostics._load import RunLoadError, load_run
from lvspc_core.harness.report import aggregate, find_runs, report
from lvspc_core.harness.runner import controller_settings, run
from lvspc_core.perception.ensemble import Normaliser
from lvspc_core.switching import SwitchingController, SwitchingLearner, confidence
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL, TOY_SPRING_MODEL, ToyTrackEnv



class OracleEnsemble:
    """Perception that reads the toy env's true position, with a fixed σʸ (in units of a label std of 0.5)."""

    def __init__(self, env: ToyTrackEnv, sigma: float) -> None:
        self.env, self.sigma = env, sigma
        self.normaliser = Normaliser(np.zeros(1), np.full(1, 0.5))

    def predict(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu = torch.tensor([[float(self.env._state[0])]], dtype=torch.float32)
        return mu, torch.full_like(mu, self.sigma**2)


def controller(pairing: Pairing, env: ToyTrackEnv, sigma: float, tmp_path: Path) -> Controller:
    config = toy_config(tmp_path / "cache", variant="no-gp", compile_dynamics=False)
    return Controller(pairing, OracleEnsemble(env, sigma), controller_settings(config, pairing), torch.device("cpu"), torch.float32)  # type: ignore[arg-type]


def pairings() -> tuple[Pairing, Pairing]:
    registry = two_model_registry()
    return registry.pairing(TOY_MODEL, TOY_ENV), registry.pairing(TOY_SPRING_MODEL, TOY_ENV)


TASK = ToyTrackEnv().test_tasks()[0]


def test_confidence_is_the_mean_sigma_over_the_label_std() -> None:
    assert confidence(torch.tensor([0.04, 0.16]), torch.tensor([0.5, 1.0])) == pytest.approx((0.2 / 0.5 + 0.4 / 1.0) / 2)


@pytest.mark.parametrize(("sigmas", "decider"), [((0.05, 0.2), TOY_MODEL), ((0.2, 0.05), TOY_SPRING_MODEL)])
def test_the_model_whose_ensemble_is_more_confident_decides_every_step(sigmas: tuple[float, float], decider: str, tmp_path: Path) -> None:
    env = ToyTrackEnv()
    (a, b), steps = pairings(), 8
    switching = SwitchingController([controller(a, env, sigmas[0], tmp_path), controller(b, env, sigmas[1], tmp_path)])
    result = switching.episode(env, TASK, 0, 0.0, steps)
    assert result.details["decisions"] == {TOY_MODEL: steps if decider == TOY_MODEL else 0, TOY_SPRING_MODEL: steps if decider == TOY_SPRING_MODEL else 0}
    # every model keeps a row of D for every step, with its own μʸ and the action applied
    assert {name: len(t) for name, t in result.trajectory.items()} == {TOY_MODEL: steps, TOY_SPRING_MODEL: steps}
    np.testing.assert_array_equal(result.trajectory[TOY_MODEL].u, result.trajectory[TOY_SPRING_MODEL].u)
    np.testing.assert_allclose(result.trajectory[TOY_MODEL].var_y, sigmas[0] ** 2, rtol=1e-6)


def test_switching_with_an_identical_model_changes_no_action(tmp_path: Path) -> None:
    """A copy of the model is never more confident (ties go to the first), and its own filter draws from its own
    generator: the actions are the single controller's, exactly."""
    a, _ = pairings()
    copy = dataclasses.replace(a, model=dataclasses.replace(a.model, name="toy_copy"))
    env = ToyTrackEnv()
    alone = controller(a, env, 0.1, tmp_path).episode(env, TASK, 3, 0.5, 10)
    switching = SwitchingController([controller(a, env, 0.1, tmp_path), controller(copy, env, 0.1, tmp_path)])
    both = switching.episode(env, TASK, 3, 0.5, 10)
    assert both.details["decisions"] == {TOY_MODEL: alone.steps, "toy_copy": 0}
    np.testing.assert_array_equal(both.trajectory[TOY_MODEL].u, alone.trajectory.u)
    np.testing.assert_array_equal(both.trajectory["toy_copy"].u, alone.trajectory.u)


def test_the_model_taking_over_plans_on_from_the_last_plan(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the decision alternating, each command starts from the plan the other model made a step before,
    shifted once; without the hand-over it would start from its own plan of two steps before."""
    env = ToyTrackEnv()
    a, b = pairings()
    switching = SwitchingController([controller(a, env, 0.1, tmp_path), controller(b, env, 0.1, tmp_path)])
    turn = iter(range(100))
    monkeypatch.setattr(switching, "choose", lambda seen: (TOY_MODEL, TOY_SPRING_MODEL)[next(turn) % 2])
    commands: list[tuple[int, torch.Tensor, torch.Tensor]] = []
    command = MPPI.command

    def spy(self: MPPI, *args: Any) -> torch.Tensor:
        start = self.warm_start()
        u = command(self, *args)
        commands.append((id(self), start, self.plan.clone()))
        return u

    monkeypatch.setattr(MPPI, "command", spy)
    result = switching.episode(env, TASK, 0, 0.0, 6)
    assert result.details["decisions"] == {TOY_MODEL: 3, TOY_SPRING_MODEL: 3}
    for (before, _, plan), (planner, start, _) in zip(commands, commands[1:]):
        assert planner != before
        torch.testing.assert_close(start, torch.cat([plan[1:], torch.zeros(1, 1)]))


def test_models_that_cannot_hand_over_are_refused(tmp_path: Path) -> None:
    a, _ = pairings()
    wide = dataclasses.replace(a, model=dataclasses.replace(a.model, name="toy_wide", control_lower=(-2.0,), control_upper=(2.0,)))
    env = ToyTrackEnv()
    with pytest.raises(ValueError, match="same control bounds"):
        SwitchingController([controller(a, env, 0.1, tmp_path), controller(wide, env, 0.1, tmp_path)])
    with pytest.raises(ValueError, match="two or more distinct"):
        SwitchingController([controller(a, env, 0.1, tmp_path)])


def test_switch_models_must_be_other_models_and_exclude_videos() -> None:
    with pytest.raises(ConfigError, match="must name other models"):
        resolve_config(overrides={"model": "cartpole", "switch_models": ["cartpole"]})
    with pytest.raises(ConfigError, match="record_episodes is not available"):
        resolve_config(overrides={"model": "cartpole", "switch_models": ["other"], "record_episodes": [1]})
    config = resolve_config(overrides={"model": "cartpole", "switch_models": ["a", "b=path/e.safetensors"]})
    assert config.switch_entries == [("a", None), ("b", "path/e.safetensors")]


def test_a_switching_run_records_each_model_and_resumes(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    config = toy_config(tmp_path / "cache", episodes=2, eval_tasks=1, switch_models=(TOY_SPRING_MODEL,))
    out = tmp_path / "run"
    run(config, out, two_model_registry(), progress=False)
    summary = run(config, out, two_model_registry(), resume=True, progress=False, resume_overrides={"episodes": 3})
    metrics = read_lines(out / "metrics.jsonl")
    assert [m["episode"] for m in metrics] == [1, 2, 3]
    for m in metrics:
        decisions = {name: entry["decisions"] for name, entry in m["models"].items()}
        assert set(decisions) == {TOY_MODEL, TOY_SPRING_MODEL} and sum(decisions.values()) == m["steps"]
    assert set(summary["final_rho"]) == {TOY_MODEL, TOY_SPRING_MODEL} and set(summary["switch_checkpoints"]) == {TOY_SPRING_MODEL}
    plugins = json.loads((out / "plugins.json").read_text())
    assert [s["model"] for s in plugins["switch_models"]] == [TOY_SPRING_MODEL]
    for task in read_lines(out / "evaluations.jsonl")[-1]["tasks"]:
        assert sum(task["decisions"].values()) == task["steps"]
    # a report keeps it apart from single-model runs, and the replaying diagnostics refuse it in one line
    assert list(aggregate(find_runs(out))) == [(f"{TOY_MODEL}+{TOY_SPRING_MODEL}", TOY_ENV)]
    assert f"{TOY_MODEL}+{TOY_SPRING_MODEL}" in report(out, video=False).markdown.read_text()
    with pytest.raises(RunLoadError, match="switches between simple models"):
        load_run(out, two_model_registry())


def test_a_saved_state_of_other_models_is_refused(tmp_path: Path) -> None:
    env = ToyTrackEnv()
    a, b = pairings()
    learner = SwitchingLearner(SwitchingController([controller(a, env, 0.1, tmp_path), controller(b, env, 0.1, tmp_path)]), env, [TASK], 0, 2, 10, (), {})
    state = learner.state()
    state["controllers"] = {TOY_MODEL: state["controllers"][TOY_MODEL]}
    with pytest.raises(ValueError, match="switches between"):
        learner.load_state(state)


def test_each_model_plans_at_the_same_fraction_of_its_own_costs_beta_max(tmp_path: Path) -> None:
    env = ToyTrackEnv()
    a, b = pairings()
    b = dataclasses.replace(b, cost=dataclasses.replace(b.cost, beta_max=4.0))
    first, second = controller(a, env, 0.1, tmp_path), controller(b, env, 0.1, tmp_path)
    assert (first.beta_max, second.beta_max) == (1.0, 4.0)
    switching = SwitchingController([first, second])
    switching.begin(TASK, 0.25)
    assert (first._current().beta, second._current().beta) == (0.25, 1.0)


def test_a_model_whose_numbers_go_bad_leaves_the_episode_and_the_other_goes_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = ToyTrackEnv()
    a, b = pairings()
    confident, other = controller(a, env, 0.05, tmp_path), controller(b, env, 0.2, tmp_path)
    track = Controller.track

    def breaks_at_step_3(self: Controller, mu: torch.Tensor, var: torch.Tensor) -> Any:
        if self is confident and self._current().step == 3:
            raise EpisodeFailure("non-finite belief (filtering, GP-UKF) at step 3")
        return track(self, mu, var)

    monkeypatch.setattr(Controller, "track", breaks_at_step_3)
    result = SwitchingController([confident, other]).episode(env, TASK, 0, 0.0, 8)
    assert result.failure_reason == "time limit" and result.steps == 8
    assert result.details["dropped"] == {TOY_MODEL: "non-finite belief (filtering, GP-UKF) at step 3"}
    assert result.details["decisions"] == {TOY_MODEL: 2, TOY_SPRING_MODEL: 6}
    assert {name: len(t) for name, t in result.trajectory.items()} == {TOY_MODEL: 2, TOY_SPRING_MODEL: 8}
    # with no model left, the episode fails as it does with one
    monkeypatch.setattr(Controller, "track", lambda self, mu, var: (_ for _ in ()).throw(EpisodeFailure("non-finite belief at step 1")))
    alone = SwitchingController([controller(a, env, 0.05, tmp_path), controller(b, env, 0.2, tmp_path)]).episode(env, TASK, 0, 0.0, 8)
    assert alone.failure_reason == "non-finite belief at step 1" and not alone.success and alone.steps == 1
