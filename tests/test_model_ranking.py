"""``lvspc select``: the true toy model outranks a wrong one, the likelihood is the Kalman filter's, bad input is one line.

The toy env (lvspc_core/testing/toys.py) is a damped double integrator; ``toy_integrator`` is its simple model
(other mass and damping, no drag) and ``toy_spring`` adds a spring the env does not have. Both see the env through
the same dot renderer, so the ranking must come from the dynamics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _toy_run import toy_config, two_model_registry
from scipy.stats import multivariate_normal

from lvspc_core.cli import main
from lvspc_core.harness.model_ranking import ModelScore, one_step_log_likelihood, rank, select
from lvspc_core.testing.toys import TOY_DT, TOY_ENV, TOY_MODEL, TOY_SPRING_MODEL
from lvspc_core.trajectory import Trajectory

#: Enough perception training that the ensemble reads the dot's position (σʸ ≈ 5-10% of the label spread; ~15 s of CPU).
TRAINING = {
    "perception.trajectories": 300,
    "perception.steps": 10,
    "perception.epochs": 10,
    "perception.patience": 10,
    "perception.members": 3,
    "perception.conv_channels": [8, 16, 16, 16],
    "perception.hidden": 64,
    "sysid.uncertainty_threshold": 0.3,
}



@pytest.fixture(scope="module")
def selection(tmp_path_factory):
    cache = tmp_path_factory.mktemp("select-cache")
    return select(two_model_registry(), toy_config(cache, **TRAINING), TOY_ENV, steps=120, seed=0)


def test_the_true_model_ranks_first(selection) -> None:
    ranked = [s.model for s in selection.ranking]
    assert ranked == [TOY_MODEL, TOY_SPRING_MODEL]
    true, wrong = selection.ranking
    # The same renderer: perception is alike (both in regime), the dynamics decide.
    assert true.in_regime == wrong.in_regime == [True, True]
    assert true.sigma_ratio < 0.3 and wrong.sigma_ratio < 0.3
    assert true.log_likelihood > wrong.log_likelihood + 10
    assert true.transitions == wrong.transitions > 100
    assert selection.skipped == {}


def test_the_json_and_figure(selection, tmp_path) -> None:
    from lvspc_core.harness.model_ranking import write

    json_path, png_path = write(selection, tmp_path)
    stored = json.loads(json_path.read_text())
    assert [r["model"] for r in stored["ranking"]] == [TOY_MODEL, TOY_SPRING_MODEL]
    assert [r["rank"] for r in stored["ranking"]] == [1, 2]
    assert stored["log"] == {"steps": 120, "seed": 0, "episodes": selection.episodes}
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _score(model: str, gate: float, likelihood: float, sigma: float) -> ModelScore:
    return ModelScore(model, "r", "c", sigma, [sigma], likelihood, 10, gate, [gate >= 0.5], 0.05, [], [], "")


def test_the_ranking_rule() -> None:
    scores = [
        _score("out_of_regime_but_likely", 0.0, 5.0, 0.1),
        _score("likely", 1.0, 2.0, 0.5),
        _score("less_likely", 1.0, 1.0, 0.1),
        _score("as_likely_less_certain", 0.5, 2.0, 0.9),
    ]
    assert [s.model for s in rank(scores)] == ["likely", "as_likely_less_certain", "less_likely", "out_of_regime_but_likely"]


def test_the_likelihood_is_the_kalman_filters(tmp_path) -> None:
    """For the linear toy model the UKF is exact: compare with a hand-written Kalman filter and scipy."""
    registry = two_model_registry()
    pairing = registry.pairing(TOY_MODEL, TOY_ENV)
    config = toy_config(tmp_path)
    rng = np.random.default_rng(3)
    steps = 12
    traj = Trajectory(rng.uniform(-1, 1, (steps, 1)), rng.uniform(0.01, 0.05, (steps, 1)), rng.uniform(-1, 1, (steps, 1)))
    mass, damping = 1.2, 0.3
    label_std = np.array([0.7])
    got, transitions = one_step_log_likelihood(pairing, np.array([mass, damping]), [traj], config.filter, label_std)

    a = np.array([[1.0, TOY_DT * (1 - TOY_DT * damping)], [0.0, 1 - TOY_DT * damping]])
    b = np.array([TOY_DT**2 / mass, TOY_DT / mass])
    q = config.filter.process_noise_floor * np.eye(2)
    c = np.array([[1.0, 0.0]])
    mean = np.array([traj.mu_y[0, 0], 0.0])
    cov = np.diag([traj.var_y[0, 0], pairing.model.unobserved_initial_std**2])
    total = 0.0
    for t in range(steps - 1):
        mean, cov = a @ mean + b * traj.u[t, 0], a @ cov @ a.T + q
        s = c @ cov @ c.T + traj.var_y[t + 1, 0]
        total += multivariate_normal(c @ mean, s).logpdf(traj.mu_y[t + 1])
        gain = cov @ c.T / s
        mean, cov = mean + (gain * (traj.mu_y[t + 1] - c @ mean)).ravel(), cov - gain @ c @ cov
    assert transitions == steps - 1
    assert got == pytest.approx(total / (steps - 1) + np.log(0.7), rel=1e-9)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--env", "no_such_env"], "no env named 'no_such_env'"),
        (["--env", "fragile"], "no installed simple model has a renderer and a cost for env"),
        (["--env", "toy_track", "--models", "toy_integrator,cartpole"], "--models cartpole"),
        (["--env", "toy_track", "--steps", "1"], "--steps must be at least 2"),
    ],
)
def test_bad_input_is_one_line(fake_dist, capsys, tmp_path, argv, says) -> None:
    fragile = (
        "import dataclasses\nfrom lvspc_core import hookimpl\nfrom lvspc_core.testing.toys import toy_env_spec\n"
        "@hookimpl\ndef lvspc_register_envs():\n    return [dataclasses.replace(toy_env_spec(), name='fragile')]\n"
    )
    fake_dist("lvspc-toy", "1.0.0", {"toy": "sel_toy_plugin:plugin"}, {"sel_toy_plugin": "from lvspc_core.testing.toys import ToyPlugin\nplugin = ToyPlugin()\n"})
    fake_dist("lvspc-fragile", "0.3.0", {"fragile": "sel_fragile_plugin"}, {"sel_fragile_plugin": fragile})
    code = main(["select", *argv, "--preset", "smoke", "--no-progress", "--out", str(tmp_path / "out"), "--set", f"cache_dir={tmp_path}"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and says in err, err
    assert not (tmp_path / "out").exists()


def test_the_command_writes_its_outputs(fake_dist, capsys, tmp_path: Path) -> None:
    fake_dist("lvspc-toy", "1.0.0", {"toy": "sel_toy_plugin2:plugin"}, {"sel_toy_plugin2": "from lvspc_core.testing.toys import ToyPlugin\nplugin = ToyPlugin()\n"})
    out = tmp_path / "out"
    argv = ["select", "--env", TOY_ENV, "--models", TOY_MODEL, "--steps", "30", "--preset", "smoke", "--no-progress", "--out", str(out)]
    assert main([*argv, "--set", f"cache_dir={tmp_path / 'cache'}"]) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[1].split()[:2] == ["1", TOY_MODEL]
    assert json.loads((out / "selection.json").read_text())["ranking"][0]["model"] == TOY_MODEL
    assert (out / "selection.png").exists()


def test_a_folder_of_other_files_is_refused_before_any_work(fake_dist, capsys, tmp_path: Path) -> None:
    fake_dist("lvspc-toy", "1.0.0", {"toy": "sel_toy_plugin3:plugin"}, {"sel_toy_plugin3": "from lvspc_core.testing.toys import ToyPlugin\nplugin = ToyPlugin()\n"})
    out = tmp_path / "mine"
    out.mkdir()
    (out / "selection.json").write_text("my own notes")
    code = main(["select", "--env", TOY_ENV, "--preset", "smoke", "--no-progress", "--out", str(out), "--set", f"cache_dir={tmp_path / 'cache'}"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "choose another --out" in err, err
    assert (out / "selection.json").read_text() == "my own notes"
    assert not (tmp_path / "cache").exists()  # refused before any ensemble was trained


def test_a_prediction_that_breaks_is_a_numerical_failure_not_a_crash(tmp_path) -> None:
    """A model whose prediction goes NaN must reach ``score_model``'s ``likelihood_failure``, which catches only
    numerical errors: torch's ValueError for a NaN covariance is one."""
    from lvspc_core.algorithm import NUMERICAL_ERRORS

    pairing = two_model_registry().pairing(TOY_MODEL, TOY_ENV)
    rng = np.random.default_rng(3)
    traj = Trajectory(rng.uniform(-1, 1, (5, 1)), rng.uniform(0.01, 0.05, (5, 1)), rng.uniform(-1, 1, (5, 1)))
    with pytest.raises(NUMERICAL_ERRORS, match="transition 0 is no Gaussian"):
        one_step_log_likelihood(pairing, np.array([np.nan, 0.3]), [traj], toy_config(tmp_path).filter, np.array([0.7]))
