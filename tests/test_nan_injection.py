"""A NaN/inf or failed factorisation ends one episode (or skips one learning step), never the run."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from _toy_run import read_lines, toy_config, toy_registry
from lvspc_core import algorithm
from lvspc_core.contracts import protocol
from lvspc_core.harness import runner
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.testing.toys import toy_model


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def episode(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Tracks which training episode the runner is rolling out (0 during evaluations)."""
    current = {"episode": 0}
    original = algorithm.Controller.episode
    seeds = {protocol.episode_seed(0, k): k for k in range(1, 10)}

    def rollout(self: algorithm.Controller, env: Any, task: Any, seed: int, *args: Any, **kwargs: Any) -> algorithm.EpisodeResult:
        current["episode"] = seeds.get(seed, 0)
        return original(self, env, task, seed, *args, **kwargs)

    monkeypatch.setattr(algorithm.Controller, "episode", rollout)
    return current


def test_nan_in_gp_variance_and_linalg_error_in_filter_fail_only_their_episodes(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch, episode: dict[str, int]
) -> None:
    variance = TransitionGP.variance

    def nan_variance(self: TransitionGP, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        v = variance(self, z, u)
        return torch.full_like(v, float("nan")) if episode["episode"] == 2 else v

    step = algorithm.GPUKF.step
    calls = {"n": 0}

    def broken_step(self: Any, *args: Any, **kwargs: Any) -> Any:
        if episode["episode"] == 3:
            calls["n"] += 1
            if calls["n"] == 3:  # the 4th step of episode 3: Cholesky of an indefinite matrix
                torch.linalg.cholesky(torch.tensor([[1.0, 2.0], [2.0, 1.0]]))
        return step(self, *args, **kwargs)

    monkeypatch.setattr(TransitionGP, "variance", nan_variance)
    monkeypatch.setattr(algorithm.GPUKF, "step", broken_step)
    summary = runner.run(toy_config(cache, episodes=4, eval_tasks=1), tmp_path / "run", toy_registry(), progress=False)

    metrics = read_lines(tmp_path / "run" / "metrics.jsonl")
    assert [m["episode"] for m in metrics] == [1, 2, 3, 4] and summary["episodes"] == 4
    # MPPI ignores samples of non-finite cost; the filter's process noise Q(z, u) is the GP's σ² at step 2,
    # where the NaN covariance either comes out of the update or fails the sigma points' Cholesky
    assert re.fullmatch(r"(non-finite belief \(filtering, GP-UKF\)|numerical error \(filtering\)) at step 2(: LinAlgError: .*)?", metrics[1]["failure_reason"])
    assert not metrics[1]["success"] and metrics[1]["steps"] == 2
    assert metrics[2]["failure_reason"].startswith("numerical error (filtering) at step 4: LinAlgError")
    assert metrics[2]["steps"] == 4
    for m in (metrics[0], metrics[3]):  # the neighbours ran normally
        assert m["failure_reason"] is None or "non-finite" not in m["failure_reason"]
        assert "numerical" not in (m["failure_reason"] or "")
    assert [e["episode"] for e in read_lines(tmp_path / "run" / "evaluations.jsonl")] == [0, 2, 4]


def test_failed_sysid_and_gp_fit_skip_learning_and_keep_the_previous_state(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch, episode: dict[str, int]
) -> None:
    identify = algorithm.identify
    fit = TransitionGP.fit
    kept: dict[str, dict[str, torch.Tensor]] = {}

    def failing_identify(*args: Any, **kwargs: Any) -> Any:
        if episode["episode"] == 2:
            raise FloatingPointError("injected: NaN in the NLL")
        return identify(*args, **kwargs)

    def corrupting_fit(self: TransitionGP, *args: Any, **kwargs: Any) -> dict[str, Any]:
        if episode["episode"] == 2:
            kept["before"] = {k: v.clone() for k, v in self.state_dict().items()}
            out = fit(self, *args, **kwargs)
            with torch.no_grad():
                next(self.parameters()).fill_(float("nan"))
            return out
        return fit(self, *args, **kwargs)

    monkeypatch.setattr(algorithm, "identify", failing_identify)
    monkeypatch.setattr(TransitionGP, "fit", corrupting_fit)
    original_learn = algorithm.Controller.learn

    def learn(self: algorithm.Controller, *args: Any, **kwargs: Any) -> dict[str, Any]:
        stats = original_learn(self, *args, **kwargs)
        if episode["episode"] == 2:
            kept["restored"] = {k: v.clone() for k, v in self.gp.state_dict().items()}
            kept["rho_after_2"] = self.rho.copy()
        return stats

    monkeypatch.setattr(algorithm.Controller, "learn", learn)
    runner.run(toy_config(cache, episodes=3, eval_tasks=1), tmp_path / "run", toy_registry(), progress=False)

    metrics = read_lines(tmp_path / "run" / "metrics.jsonl")
    assert [m["episode"] for m in metrics] == [1, 2, 3]
    assert metrics[1]["sysid_failure"].startswith("FloatingPointError: injected: NaN in the NLL; kept ρ")
    assert metrics[1]["gp_failure"].startswith("FloatingPointError: the GP fit produced a non-finite")
    assert "gp" not in metrics[1] and "sysid" not in metrics[1]
    assert "gp_failure" not in metrics[0] and "gp_failure" not in metrics[2] and "sysid_failure" not in metrics[2]
    np.testing.assert_array_equal(kept["rho_after_2"], np.asarray(metrics[0]["rho"]))
    # the GP after the failed fit is exactly the one before it
    assert kept["before"].keys() == kept["restored"].keys()
    for k, v in kept["before"].items():
        torch.testing.assert_close(kept["restored"][k], v, rtol=0, atol=0, equal_nan=True)
    assert toy_model().parameter_dim == len(metrics[1]["rho"])
    assert all(torch.isfinite(p).all() for p in kept["restored"].values() if p.is_floating_point() and p.numel() and not torch.isinf(p).any())
