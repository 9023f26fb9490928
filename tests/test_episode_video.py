"""Episode videos: x/y pairs found by name, one GIF frame per recorded step, the observation shown."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from lvspc_core.harness.episode_video import position_pairs, render_episode_video
from lvspc_core.harness.results import RunDirectory


def test_position_pairs_match_x_y_tokens() -> None:
    assert position_pairs(["p_x_cart", "p_x_mass", "p_y_mass", "v_x_cart"]) == [(1, 2)]
    assert position_pairs(["p_L_x", "p_L_y", "p_L_z", "p_R_x", "p_R_y", "p_R_z"]) == [(0, 1), (3, 4)]
    assert position_pairs(["x", "v"]) == []


def test_episode_video_has_one_frame_per_step_and_shows_the_observation(tmp_path: Path) -> None:
    rd = RunDirectory(tmp_path / "run")
    steps, horizon = 6, 4
    frames = []
    for t in range(steps):
        image = np.zeros((1, 16, 16), dtype=np.float32)
        image[0, 8, 2 + 2 * t] = 1.0
        z = np.array([0.1 * t, 0.2 * t, -0.5, 0.0, 0.0])
        plan = z + np.outer(np.arange(horizon + 1), [0.1, 0.1, 0.0, 0.0, 0.0])
        frames.append({"image": image, "mu_y": z[:3], "sigma_y": np.full(3, 0.05), "belief": z, "plan": plan if t != 2 else np.zeros(0)})
    meta = {"state_names": ["p_x_cart", "p_x_mass", "p_y_mass", "v_x_cart", "omega"], "task": {"goal": [0.5, -0.4], "radius": 0.1},
            "model": "cartpole", "env": "tether", "variant": "full", "seed": 0, "episode": 1, "success": True}
    npz = rd.save_episode(1, frames, meta)
    with np.load(npz) as f:
        assert f["plan"].shape == (steps, horizon + 1, 5) and np.isnan(f["plan"][2]).all()
        assert json.loads(str(f["meta"]))["task"]["goal"] == [0.5, -0.4]
    gif = render_episode_video(npz, tmp_path / "episode.gif", stride=1)
    video = iio.imread(gif, index=None)
    assert video.shape[0] == steps and video.shape[-1] == 3
    assert not np.array_equal(video[0], video[-1])  # the dot moved, the plots grew
    assert len(iio.imread(render_episode_video(npz, tmp_path / "strided.gif", stride=2), index=None)) == 3
