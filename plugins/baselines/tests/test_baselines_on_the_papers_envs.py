"""Smoke runs of both baselines on the paper's two complex envs, through the harness as ``lvspc baseline``
runs them: the tethered mass (RGB frames, cart-pole pre-training elsewhere) and the rope (RGBD frames as four
channels, here also pre-trained on the rigid link). The toys test the harness's logic; these test that the
real envs' frames, bounds and events reach each agent and that it learns from them without a NaN.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from lvspc_core.contracts.registry import load_plugins
from lvspc_core.harness.baseline import resolve_baseline_config, run_baseline

#: The loss keys each baseline reports per episode (what its learning step computed).
LOSSES = {
    "curl": {"critic_loss", "actor_loss", "alpha", "alpha_loss", "curl_loss", "curl_accuracy"},
    "planet": {"loss", "image_nll", "reward_nll", "kl", "grad_norm"},
}
#: The task events each env counts per episode.
EVENTS = {
    "tether": {"goal_reached", "tether_collision", "cart_collision", "off_screen"},
    "rope": {"goal_reached", "obstacle_contact", "snagged"},
}
MAX_STEPS = 24


@pytest.fixture(scope="module")
def registry():
    return load_plugins(strict=False)


@pytest.mark.parametrize(
    ("algo", "env", "pretrain_on"),
    [("curl", "tether", None), ("planet", "tether", None), ("curl", "rope", "rigid_link"), ("planet", "rope", None)],
)
def test_a_smoke_run_learns_from_the_envs_frames_and_evaluates_its_test_tasks(
    registry, tmp_path: Path, algo: str, env: str, pretrain_on: str | None
) -> None:
    config = resolve_baseline_config(
        registry,
        algo=algo,
        env=env,
        pretrain_on=pretrain_on,
        preset="smoke",
        device="cpu",
        overrides={"episodes": 2, "eval_every": 2, "eval_tasks": 1, "max_steps": MAX_STEPS},
    )
    summary = run_baseline(config, tmp_path, registry, progress=False)

    metrics = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [m["episode"] for m in metrics] == [1, 2]
    repeat = config.hyperparameters["action_repeat"]
    assert all(m["steps"] <= MAX_STEPS and m["decisions"] == math.ceil(m["steps"] / repeat) for m in metrics)
    # the env's own events reach the record (the rope's snag, the tether's collisions)
    assert all(set(m["events"]) == EVENTS[env] for m in metrics)
    for m in metrics:
        assert LOSSES[algo] <= set(m["losses"]), m["losses"]
        assert all(math.isfinite(v) for v in m["losses"].values()), m["losses"]
    assert [e["episode"] for e in summary["evaluations"]] == [0, 2]
    assert summary["env_steps"] == sum(m["steps"] for m in metrics)
    if pretrain_on is not None:
        assert summary["pretrain_on"] == pretrain_on and summary["pretrain_episodes"] >= 1
        assert (tmp_path / "pretrain.jsonl").read_text().strip()
