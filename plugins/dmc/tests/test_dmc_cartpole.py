"""The cart-pole model's renderer against the env's own frames, and its cost on the env's true states."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lvspc_cartpole import RAIL_Y
from lvspc_core.control.cost import PlanningCost

from lvspc_dmc.cost import POSITION_ENTRIES, UprightCost
from lvspc_dmc.env import DmcEnv
from lvspc_dmc.renderer import CartpoleSceneRenderer


def _model_states(true_states: np.ndarray) -> np.ndarray:
    """DMC's (slider, hinge, their velocities) → the cartpole model's (p_x_cart, p_x_mass, p_y_mass, v, ω) for
    DMC's 1 m pole, hinge 0 upright and positive towards +x."""
    x, angle, v, omega = true_states.T
    return np.stack([x, x + np.sin(angle), RAIL_Y + np.cos(angle), v, omega], axis=1)


def test_the_renderer_with_the_plain_appearance_draws_the_envs_own_frames() -> None:
    env, renderer = DmcEnv("cartpole", "swingup", 64, control_steps=5), CartpoleSceneRenderer(64)
    try:
        obs, info = env.reset(seed=0, options={"task": {"seed": 3}})
        frames, states = [obs], [info["true_state"]]
        for a in np.linspace(-1.0, 1.0, 12)[:, None]:  # the pole swings away from hanging
            obs, _, _, _, info = env.step(a)
            frames.append(obs)
            states.append(info["true_state"])
        plain = {"tint": np.ones((len(states), *renderer._rgba[:, :3].shape)), "noise": np.zeros((len(states), 3, 64, 64))}
        drawn = renderer.render(_model_states(np.array(states)), plain)
        np.testing.assert_allclose(drawn, np.array(frames), atol=1.5 / 255)
        assert np.abs(np.diff(drawn, axis=0)).max() > 0.1  # the frames do change along the episode
    finally:
        env.close()


def test_the_cost_is_lowest_upright_and_centred_and_forgets_the_goal_after_the_top() -> None:
    cost = UprightCost({"seed": 0}, torch.device("cpu"), torch.float64)
    hanging, tilted, up, up_off_centre = _model_states(np.array([[0, np.pi, 0, 0], [0, 0.5, 0, 0], [0, 0, 0, 0], [1.0, 0, 0, 0]]))
    z = torch.tensor(np.array([[hanging, tilted, up, up_off_centre]]))
    terms = PlanningCost(cost, POSITION_ENTRIES).terms(z, torch.zeros_like(z), torch.zeros(1, 4, 1, dtype=torch.float64), beta=0.0)
    assert terms["upright"][0].tolist() == pytest.approx([1.0, 0.5 * (1 - np.cos(0.5)), 0.0, 0.0], abs=1e-9)
    assert terms["goal"][0, :3].tolist() == pytest.approx([2.0, 2 * np.sin(0.25), 0.0], abs=1e-5)
    assert terms["goal"][0, 3] == 0.0  # the top was reached at the step before: delta_g switched the goal off
    assert terms["centre"][0].tolist() == pytest.approx([0.0, 0.0, 0.0, 0.1], abs=1e-12)
    assert cost.reached(z)[0].tolist() == [False, False, True, True]

