"""``lvspc diagnose sigma_chain`` and ``plan_choice``: a run's D replayed for the env's events, the σ measures on
them, and MPPI's weights with and without β·σᶻ.

References: the replay against the runner's own per-episode event counts (metrics.jsonl); the measures against
hand-computed norms; the σ table against gpytorch's own predictive variance at the filter's states; the plan
choice against two analytic cases (σᶻ constant: β changes no weight; σᶻ only where samples collide: β moves
weight off them).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core.harness import runner
from lvspc_core.cli import main
from lvspc_core.config import MPPIConfig
from lvspc_core.control.cost import PlanningCost
from lvspc_core.control.mppi import MPPI
from lvspc_core.diagnostics import _replay, plan_choice, sigma_chain
from lvspc_core.diagnostics._load import FinishedRun, load_run
from lvspc_core.diagnostics.events import auc
from lvspc_core.diagnostics.regional_sigma import visited_states
from lvspc_core.contracts.protocol import episode_seed
from lvspc_core.harness.results import read_jsonl
from lvspc_core.contracts.specs import TaskTerms

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> FinishedRun:
    """A finished 3-episode `full` toy run (it fits a GP), every episode's frames recorded."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("chain")
    runner.run(toy_config(root / "cache", variant="full", record_episodes=(1, 2, 3)), root / "run", toy_registry(), progress=False)
    return load_run(root / "run", toy_registry())


@pytest.fixture
def toy_cli(finished: FinishedRun, monkeypatch: pytest.MonkeyPatch) -> str:
    registry = toy_registry()
    monkeypatch.setattr("lvspc_core.contracts.registry.load_plugins", lambda *args, **kwargs: registry)
    return str(finished.path)


def _replayed(run: FinishedRun) -> list[_replay.Replayed]:
    seeds = [episode_seed(run.config.seed, k) for k in range(1, len(run.data()) + 1)]
    return _replay.replay(run.pairing.env.factory, run.data(), seeds, run.max_steps)


# ------------------------------------------------------------------------------------------- labels, replay
def test_before_marks_the_last_decisions_ahead_of_each_firing_frame() -> None:
    fired = np.array([False, False, False, True, False, False, True])  # frames 0..6, decisions 0..5
    np.testing.assert_array_equal(_replay.before(fired, 2), [False, True, True, False, True, True])
    np.testing.assert_array_equal(_replay.before(fired, 1), [False, False, True, False, False, True])
    np.testing.assert_array_equal(_replay.before(np.array([True, False]), 3), [False])  # frame 0 is no decision's future
    with pytest.raises(ValueError, match="horizon 0 must be at least 1"):
        _replay.before(fired, 0)


def test_a_flag_compares_an_info_entry_with_its_threshold() -> None:
    flag = _replay.parse_flag("slack=tether_extension<0.97")
    assert flag == _replay.Flag("slack", "tether_extension", "<", 0.97)
    assert flag({"tether_extension": 0.9}) and not flag({"tether_extension": 0.97})
    assert _replay.parse_flag("fast=speed>2")({"speed": 3.0})
    with pytest.raises(argparse.ArgumentTypeError, match="give NAME=KEY<VALUE"):
        _replay.parse_flag("slack")
    with pytest.raises(ValueError, match="the env's info has no 'tether_extension'"):
        flag({"speed": 1.0})


def test_the_replay_reproduces_the_runners_events_episode_by_episode(finished: FinishedRun) -> None:
    replayed = _replayed(finished)
    metrics = read_jsonl(finished.path / "metrics.jsonl")
    assert [e.decisions for e in replayed] == [len(t) for t in finished.data()] == [m["steps"] for m in metrics]
    for episode, record in zip(replayed, metrics):
        # the runner counts the steps on which each event fired, frames 1..T (after each action)
        counts = {name: int(episode.fired(name)[1:].sum()) for name in record["events"]}
        assert counts == record["events"]
    flags = _replay.labels(replayed, 2)
    assert set(flags) == {"before:goal_reached", "on:goal_reached", "before:off_screen", "on:off_screen"}
    assert all(f.shape == (sum(e.decisions for e in replayed),) for f in flags.values())


def _recorded(run: FinishedRun, episode: int) -> dict[str, np.ndarray]:
    with np.load(run.path / "episodes" / f"episode-{episode:04d}.npz", allow_pickle=False) as frames:
        return {key: frames[key] for key in frames.files}


def test_the_replayed_frames_are_the_frames_the_run_recorded(finished: FinishedRun) -> None:
    for number, episode in enumerate(_replayed(finished), start=1):
        recorded = _recorded(finished, number)["image"]
        assert len(episode.observations) == episode.decisions + 1 == recorded.shape[0] + 1
        np.testing.assert_array_equal(np.stack(episode.observations[:-1]), recorded)


def test_a_replay_that_does_not_reproduce_d_is_refused_naming_the_episode(finished: FinishedRun) -> None:
    longer = [replace(t, mu_y=np.concatenate([t.mu_y, t.mu_y[-1:]]), var_y=np.concatenate([t.var_y, t.var_y[-1:]]),
                      u=np.concatenate([t.u, t.u[-1:]])) for t in finished.data()]
    # an episode that ended before the time limit ended in the env: its extra action cannot be replayed
    ended = next(i for i, m in enumerate(read_jsonl(finished.path / "metrics.jsonl")) if m["failure_reason"] != "time limit")
    seeds = [episode_seed(finished.config.seed, k) for k in range(1, len(longer) + 1)]
    with pytest.raises(ValueError, match=rf"episode {ended + 1}: the replay ended at decision {len(longer[ended]) - 1} of"):
        _replay.replay(finished.pairing.env.factory, longer, seeds, finished.max_steps)
    with pytest.raises(ValueError, match="3 episodes in D but 2 reset seeds"):
        _replay.replay(finished.pairing.env.factory, finished.data(), seeds[:2], finished.max_steps)


# ------------------------------------------------------------------------------------------------ measures
def test_the_sigma_measures_are_the_norms_over_their_entries() -> None:
    sigma = np.array([[0.3, 0.4, 12.0], [0.0, 0.0, 1.0]])
    g = sigma_chain.GPSigma("gp", sigma, np.array([0.1, 0.2, 4.0]))
    m = g.measures(priced=(0, 1, 2), observed=(0,))
    np.testing.assert_allclose(m[sigma_chain.PRICED], [np.sqrt(0.09 + 0.16 + 144.0), 1.0])
    np.testing.assert_allclose(m[sigma_chain.OBSERVED], [0.3, 0.0])
    np.testing.assert_allclose(m[sigma_chain.NORMALISED], [np.sqrt(9 + 4 + 9), 0.25])
    assert g.measures((0, 1), (0,))[sigma_chain.PRICED] == pytest.approx([0.5, 0.0])
    assert g.unobserved_share((0, 1, 2), (0,)) == pytest.approx(np.median([(0.16 + 144) / 144.25, 1.0]))
    assert g.unobserved_share((0,), (0,)) == 0.0


def test_the_priced_entries_are_the_cost_specs(finished: FinishedRun) -> None:
    assert finished.priced_entries == (0, 1)  # the toy cost names none: every entry
    positions = replace(finished, pairing=replace(finished.pairing, cost=replace(finished.pairing.cost, sigma_entries=(0,))))
    assert positions.priced_entries == (0,)


def test_beta_needed_makes_the_contrast_worth_the_fraction_of_the_task_cost() -> None:
    delta, beta = sigma_chain.beta_needed(np.array([0.3, 0.5, 0.7]), np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 4.0]), 0.1)
    assert delta == pytest.approx(0.3) and beta == pytest.approx(0.1 * 2.0 / 0.3)
    assert beta * delta == pytest.approx(0.1 * 2.0)
    assert sigma_chain.beta_needed(np.array([0.1]), np.array([0.2]), np.array([1.0]), 0.1)[1] == float("inf")


def test_the_table_is_the_gps_sigma_at_the_filtered_states_of_d(finished: FinishedRun, toy_cli: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", "sigma_chain", toy_cli, "--before", "2", "--flag", "far=env_cost>0.5"]) == 0
    out = capsys.readouterr().out
    rows = {tuple(c.strip() for c in line.split("|")[1:4]): line.split("|")[4:7] for line in out.splitlines() if line.startswith("| ") and "---" not in line}
    controller = finished.controller(finished.config.seed)
    z, u = visited_states(controller, finished.data())
    sigma = controller.gp.gpytorch_variance(torch.as_tensor(z), torch.as_tensor(u)).sqrt().numpy()  # the reference path
    # σ₀, the prior σ: gpytorch's predictive far from every inducing point
    far = controller.gp.gpytorch_variance(torch.full((1, 2), 1e3, dtype=torch.float64), torch.zeros(1, 1, dtype=torch.float64))
    prior = far.sqrt().numpy()[0]
    np.testing.assert_allclose(controller.gp.prior_variance().sqrt().numpy(), prior, rtol=1e-6)
    replayed = _replayed(finished)
    flags = _replay.labels(replayed, 2, [_replay.Flag("far", "env_cost", ">", 0.5)])
    for name in ("before:goal_reached", "far"):
        flag = flags[name]
        assert 0 < flag.sum() < flag.size
        norm = np.linalg.norm(sigma, axis=-1)  # the toy cost prices every entry
        on, off, area = rows[(name, sigma_chain.PRICED, "marginal (the run's)")]
        assert float(on) == pytest.approx(np.median(norm[flag]), rel=5e-3)
        assert float(off) == pytest.approx(np.median(norm[~flag]), rel=5e-3)
        assert float(area) == pytest.approx(auc(norm[flag], norm[~flag]), abs=0.02)
        normalised = np.linalg.norm(sigma / prior, axis=-1)
        assert float(rows[(name, sigma_chain.NORMALISED, "marginal (the run's)")][0]) == pytest.approx(np.median(normalised[flag]), rel=5e-3)
        sigma_y = np.concatenate([np.linalg.norm(t.sigma_y, axis=-1) for t in finished.data()])
        assert float(rows[(name, "‖σʸ‖", "the ensemble")][2]) == pytest.approx(auc(sigma_y[flag], sigma_y[~flag]), abs=0.006)


def test_the_runs_own_ensemble_on_the_replayed_frames_reproduces_the_stored_sigma_y(
    finished: FinishedRun, toy_cli: str, capsys: pytest.CaptureFixture[str]
) -> None:
    checkpoint = finished.summary["perception_checkpoint"]
    mu, var = sigma_chain.perceive(finished, Path(checkpoint), _replayed(finished))
    data = finished.data()
    np.testing.assert_allclose(mu, np.concatenate([t.mu_y for t in data]), rtol=1e-5)
    np.testing.assert_allclose(var, np.concatenate([t.var_y for t in data]), rtol=1e-5)
    # exactly the ensemble on the frames each decision read, as the run recorded them
    seen = np.concatenate([_recorded(finished, k)["image"] for k in range(1, len(data) + 1)])
    reference = finished.ensemble.predict(torch.as_tensor(seen, dtype=torch.float32))
    np.testing.assert_array_equal(mu, reference[0].numpy())
    np.testing.assert_array_equal(var, reference[1].numpy())
    assert main(["diagnose", "sigma_chain", toy_cli, "--before", "2", "--ensemble", checkpoint]) == 0
    rows = [line.split("|") for line in capsys.readouterr().out.splitlines() if "| ‖σʸ‖ |" in line]
    assert {r[1]: r[4:7] for r in rows if r[3].strip() == checkpoint} == {r[1]: r[4:7] for r in rows if r[3].strip() == "the ensemble"}
    assert main(["diagnose", "sigma_chain", toy_cli, "--ensemble", checkpoint + ".missing"]) == 2
    assert "no such file; give a checkpoint written by `lvspc train`" in capsys.readouterr().err


def test_a_refit_uses_the_overrides_and_bad_input_is_one_line(toy_cli: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", "sigma_chain", toy_cli, "--refit", "objective=elbo,iterations=3"]) == 0
    out = capsys.readouterr().out
    assert "| refit objective=elbo,iterations=3 |" in out and "| marginal (the run's) |" in out
    assert main(["diagnose", "sigma_chain", toy_cli, "--refit", "objective=elbo,itrations=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "itrations: Extra inputs are not permitted" in err[0]
    assert main(["diagnose", "sigma_chain", toy_cli, "--against", "before:collision"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--against 'before:collision' is no label of this run; its labels are before:goal_reached" in err[0]


# --------------------------------------------------------------------------------------------- plan choice
class _Wall:
    """Task cost of a 1-D integrator z = (x,): reach x = 1; ``collision`` 1 per step beyond x = 0.5."""

    goal = 1.0

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        return (z[..., 0] - self.goal).abs() < 0.05

    def goal_state(self) -> torch.Tensor:
        return torch.tensor([self.goal])

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={"distance": (z[..., 0] - self.goal).abs()}, ungated={"collision": 1.0 * (z[..., 0] > 0.5).to(z.dtype)})


class _Sigma:
    """A transition model with no mean and σᶻ = ``inside`` beyond x = 0.5, ``outside`` elsewhere."""

    def __init__(self, inside: float, outside: float) -> None:
        self.inside, self.outside = inside, outside

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(z)

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: object = None) -> torch.Tensor:
        return torch.where(z[:, :1] > 0.5, self.inside**2, self.outside**2).to(z.dtype)


def _choice(transition: _Sigma, beta: float = 2.0) -> plan_choice.Choice:
    mppi = MPPI(lambda z, u: z + 0.1 * u, [-1.0], [1.0], MPPIConfig(samples=400, horizon=10, temperature=1.0),
                generator=torch.Generator().manual_seed(3), device="cpu", dtype=torch.float64, transition=transition)
    nominal = torch.full((10, 1), 0.2, dtype=torch.float64)  # heads for the wall: some samples cross it, some not
    return plan_choice.choice(mppi, PlanningCost(_Wall(), None), torch.tensor([0.2], dtype=torch.float64), nominal, beta, "collision")


def test_a_constant_sigma_changes_no_weight_and_a_sigma_on_the_colliding_samples_moves_weight_off_them() -> None:
    flat = _choice(_Sigma(0.1, 0.1))
    assert 0.1 < flat.colliding < 0.9
    assert flat.weight_beta == pytest.approx(flat.weight_zero, abs=1e-9) and flat.total_variation < 1e-9 and flat.action_shift < 1e-9
    # the uncertainty gap is β·0.1 per step over the horizon: the same for every sample
    assert flat.uncertainty_gap == pytest.approx(0.0, abs=1e-9) and flat.task_gap > 0
    marked = _choice(_Sigma(0.5, 0.0))
    assert (marked.colliding, marked.weight_zero, marked.task_gap) == (flat.colliding, flat.weight_zero, flat.task_gap)  # same samples
    assert marked.uncertainty_gap > 0.5 and marked.weight_beta < 0.8 * marked.weight_zero
    assert marked.total_variation >= marked.weight_zero - marked.weight_beta > 0.04  # the weight the colliding ones lost
    assert marked.action_shift > 0
    assert _choice(_Sigma(0.5, 0.0), beta=0.0).total_variation == 0.0


def test_plan_choice_runs_on_a_finished_run_and_names_a_missing_term(toy_cli: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", "plan_choice", toy_cli, "--event", "goal_reached", "--term", "goal", "--before", "2", "--others", "3"]) == 0
    rows = [line.split("|") for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert [r[2].strip() for r in rows] == ["before:goal_reached", "others"] and rows[1][3].strip() == "3"
    assert main(["diagnose", "plan_choice", toy_cli, "--event", "goal_reached"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the cost has no term 'collision'; its terms are goal, uncertainty: pass one with --term" in err[0]
    assert main(["diagnose", "plan_choice", toy_cli, "--event", "snag"]) == 2
    assert "the env reports no event 'snag'; its events are goal_reached, off_screen" in capsys.readouterr().err
