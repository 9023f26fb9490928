"""``lvspc_core.bridges.gym_import``: frames converted to the image spec as computed by hand, the task rules, and the guide's
Gymnasium example (MuJoCo's InvertedPendulum-v5) passing the contract suite."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lvspc_core.bridges.gym_import import LUMA, GymnasiumEnv, frames_to_images
from lvspc_core.contracts.specs import ImageSpec

RED, GREEN, BLUE, WHITE = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)


def blocks(colours: list[list[tuple[int, int, int]]], size: int) -> np.ndarray:
    """A frame of ``size``×``size`` blocks of the given colours: uint8 [rows·size, cols·size, 3]."""
    return np.kron(np.array(colours, dtype=np.uint8), np.ones((size, size, 1), dtype=np.uint8))


def test_shrinking_to_gray_averages_each_block_and_weighs_rgb_by_luma() -> None:
    image = frames_to_images(blocks([[RED, GREEN], [BLUE, WHITE]], 3), ImageSpec(2, 2))
    assert image.dtype == np.float32 and image.shape == (1, 2, 2)
    np.testing.assert_allclose(image[0], [[0.299, 0.587], [0.114, 1.0]], atol=1e-6)


def test_shrinking_rgb_averages_the_pixels_each_output_pixel_covers() -> None:
    frame = np.zeros((4, 2, 3), dtype=np.uint8)
    frame[:, 0, 0] = [0, 51, 102, 255]  # red of the left column; the output's 2 rows average pairs of rows
    image = frames_to_images(frame, ImageSpec(2, 1, streams=(3,), stream_names=("rgb",)))
    np.testing.assert_allclose(image[:, :, 0], [[(0 + 51 + 0 + 0) / 4 / 255, (102 + 255) / 4 / 255], [0, 0], [0, 0]], atol=1e-6)


def test_enlarging_is_bilinear_with_pixel_centres() -> None:
    frame = np.array([[[0, 0, 0], [200, 200, 200]]], dtype=np.uint8)  # one row: black, light grey
    image = frames_to_images(frame, ImageSpec(1, 4))
    a, b = 0.0, 200 / 255 * sum(LUMA)
    # output centres at input coordinates -0.25, 0.25, 0.75, 1.25 (clamped to the edge pixels)
    np.testing.assert_allclose(image[0, 0], [a, 0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b, b], atol=1e-6)


def test_values_span_the_specs_range_and_batches_keep_their_axes() -> None:
    frames = np.stack([blocks([[WHITE, (0, 0, 0)]], 2)] * 3)  # [3, 2, 4, 3]
    image = frames_to_images(frames, ImageSpec(1, 2, low=-1.0, high=1.0))
    assert image.shape == (3, 1, 1, 2)
    np.testing.assert_allclose(image[:, 0, 0], [[1.0, -1.0]] * 3, atol=1e-6)


def test_an_rgb_frame_cannot_fill_four_channels() -> None:
    with pytest.raises(ValueError, match=r"1 \(grayscale\) or 3 \(RGB\) channels, but the image spec has 4"):
        frames_to_images(blocks([[RED]], 2), ImageSpec(2, 2, streams=(3, 1), stream_names=("rgb", "depth")))


class Rail:
    """A stand-in Gymnasium env: a point on a rail moved by its action, terminating beyond x = 3."""

    def __init__(self) -> None:
        import gymnasium

        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = 0.0
        self.closed = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        self.x = 0.0
        return np.array([self.x]), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        assert action.dtype == np.float32 and action.shape == (1,)
        self.x += float(action[0])
        return np.array([self.x]), 0.0, self.x > 3.0, False, {}

    def render(self) -> np.ndarray:
        frame = np.zeros((8, 8, 3), dtype=np.uint8)
        frame[:, int(np.clip(self.x + 4, 0, 7))] = 255
        return frame

    def close(self) -> None:
        self.closed += 1


def rail_env(max_steps: int = 10, failures: dict | None = None, hold_steps: int = 1, start: float = 0.5) -> GymnasiumEnv:
    return GymnasiumEnv(
        Rail(), image_spec=ImageSpec(8, 8), max_steps=max_steps, tasks=[{"goal": 2.0, "start": start}], hold_steps=hold_steps,
        state=lambda env: np.array([env.x]),
        start=lambda env, task, rng: setattr(env, "x", task["start"]),
        goal=lambda z, task: abs(z[0] - task["goal"]) < 0.1,
        cost=lambda z, task: abs(z[0] - task["goal"]),
        failures=failures,
    )


def test_rules_make_the_info_and_the_episode_end() -> None:
    env = rail_env()
    obs, info = env.reset(seed=0)
    assert obs.shape == (1, 8, 8) and obs[0, 0].argmax() == 4  # x = 0.5 → column 4
    assert (info["goal_reached"], info["failed"], info["env_cost"], info["task"]) == (False, False, 1.5, {"goal": 2.0, "start": 0.5})
    _, reward, terminated, truncated, info = env.step(np.array([7.0]))  # clipped to 1
    assert info["true_state"].tolist() == [1.5] and reward == -0.5 and not (terminated or truncated)
    _, _, terminated, _, info = env.step(np.array([0.5]))
    assert info["goal_reached"] and not info["failed"] and not terminated
    env.step(np.array([1.0]))
    _, _, terminated, _, info = env.step(np.array([1.0]))  # x = 4: the wrapped env terminates
    assert terminated and info["failed"] and info["failure_reason"] == "terminated" and info["events"]["terminated"]
    env.close()
    env.close()
    assert env.env.closed == 1


def test_a_named_failure_rule_wins_and_max_steps_truncates() -> None:
    env = rail_env(max_steps=2, failures={"behind": lambda z, task: z[0] < 0.0})
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.array([-1.0]))
    assert terminated and info["failure_reason"] == "behind" and info["events"] == {"goal_reached": False, "behind": True, "terminated": False}
    _, _, _, truncated, _ = env.step(np.array([1.0]))
    assert truncated


def test_hold_steps_reach_the_goal_after_that_many_consecutive_holds() -> None:
    env = rail_env(hold_steps=3)
    env.reset(seed=0)  # x = 0.5; the goal region is |x - 2| < 0.1
    reached = [env.step(np.array([a]))[4]["goal_reached"] for a in (1.0, 0.5, 0.0, 0.5, -0.5, 0.0, 0.0)]
    # x: 1.5, 2.0 (held 1), 2.0 (2), 2.5 (the streak breaks), 2.0 (1), 2.0 (2), 2.0 (3: reached)
    assert reached == [False, False, False, False, False, False, True]
    _, info = env.reset(seed=1)  # a new episode starts a new streak
    assert not info["goal_reached"] and not env.step(np.array([1.5]))[4]["goal_reached"]


def test_hold_steps_count_the_resets_state_and_must_be_positive() -> None:
    env = rail_env(hold_steps=2, start=2.0)
    _, info = env.reset(seed=0)
    assert not info["goal_reached"]
    _, _, terminated, _, info = env.step(np.array([0.0]))
    assert info["goal_reached"] and info["events"]["goal_reached"] and not terminated
    _, info = env.reset(seed=1)  # the streak starts again: one observation held
    assert not info["goal_reached"] and env.step(np.array([0.0]))[4]["goal_reached"]
    with pytest.raises(ValueError, match="hold_steps must be at least 1"):
        rail_env(hold_steps=0)


@pytest.fixture(scope="module")
def invpend(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The guide's Gymnasium example module, written out from docs/plugin-guide.md and imported."""
    pytest.importorskip("gymnasium")
    pytest.importorskip("mujoco")
    from test_plugin_guide import guide_files

    root = tmp_path_factory.mktemp("example")
    for path, body in guide_files("example").items():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(body)
        (root / path).with_name("__init__.py").touch()
    with pytest.MonkeyPatch.context() as patch:  # module-scoped, so not the function-scoped monkeypatch fixture
        patch.syspath_prepend(str(root))
        try:
            yield importlib.import_module("lvspc_invpend.plugin")
        finally:
            for name in [n for n in sys.modules if n.startswith("lvspc_invpend")]:
                del sys.modules[name]


@pytest.mark.slow
def test_the_guides_gymnasium_example_passes_every_contract_check(invpend: Any) -> None:
    from lvspc_core.testing import check_plugin

    results = check_plugin(invpend)
    assert not [r.line() for r in results if r.failed]
    assert {r.check for r in results if r.kind == "env"} >= {"check_env_api", "check_env_info_keys", "check_env_seeded_determinism"}


def test_the_example_observes_the_mujoco_frame_at_the_spec(invpend: Any) -> None:
    env = invpend.make_env()
    try:
        obs, info = env.reset(seed=3, options={"task": env.test_tasks()[0]})
        frame = env.env.render()
    finally:
        env.close()
    assert obs.shape == (1, 64, 64) and frame.shape == (64, 64, 3)
    np.testing.assert_allclose(obs[0], frame.astype(np.float64) @ np.array(LUMA) / 255.0, atol=1e-6)
    assert abs(info["true_state"][0] - env.test_tasks()[0]["start"][0]) < 0.05
