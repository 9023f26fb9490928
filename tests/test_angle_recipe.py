"""The plugin guide's recipe for angles as labels, z = (sin θ, cos θ, θ̇), does what the guide says.

The dynamics are taken from docs/plugin-guide.md itself (the block after ``<!-- recipe: angle_dynamics.py -->``),
so the guide's code cannot rot: they integrate the pendulum exactly as the same step written on θ does,
their labels stay continuous where θ wraps at ±π, a state off the unit circle steps as its direction does,
and a model written this way passes the contract suite's model checks.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import casadi
import numpy as np
import torch

from lvspc_core.contracts.specs import Parameter, SimpleModel
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.testing.subject import Subject
from lvspc_core.testing.suite import run_checks

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "plugin-guide.md"
DT, G, LENGTH = 0.05, 9.81, 0.8


def recipe_dynamics():
    [body] = re.findall(r"<!-- recipe: angle_dynamics\.py -->\s*\n```python\n(.*?)\n```", GUIDE.read_text(), re.S)
    namespace = {"casadi": casadi, "DT": DT, "G": G}
    exec(compile(body, "plugin-guide.md:angle_dynamics.py", "exec"), namespace)  # the guide's own text
    return namespace["dynamics"]


def on_circle(theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    return np.stack([np.sin(theta), np.cos(theta), theta_dot], axis=-1)


def pendulum_model() -> SimpleModel:
    def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
        return on_circle(rng.uniform(-math.pi, math.pi, count), rng.uniform(-3.0, 3.0, count))

    return SimpleModel(
        name="angle_pendulum",
        state_names=("sin_theta", "cos_theta", "theta_dot"),
        observation_dim=2,
        control_names=("torque",),
        control_lower=(-2.0,),
        control_upper=(2.0,),
        parameters=(Parameter("length", LENGTH, 0.4, 1.6, "m"),),
        dt=DT,
        dynamics=recipe_dynamics(),
        sample_states=sample_states,
        sample_rollout_inputs=lambda rng, count, steps: (sample_states(rng, count), rng.uniform(-0.5, 0.5, (count, steps, 1))),
    )


def theta_rollout(theta: float, theta_dot: float, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same semi-implicit Euler step written on θ itself (the reference), θ wrapped into (−π, π]."""
    thetas, rates = [theta], [theta_dot]
    for u in controls:
        theta_dot = theta_dot + DT * (G / LENGTH * math.sin(theta) + u)
        theta = math.remainder(theta + DT * theta_dot, 2 * math.pi)
        thetas.append(theta)
        rates.append(theta_dot)
    return np.array(thetas), np.array(rates)


def test_the_recipe_integrates_the_pendulum_and_its_labels_do_not_jump_at_pi() -> None:
    dyn = SymbolicDynamics.from_model(pendulum_model())
    controls = np.zeros(60)
    theta, rate = theta_rollout(0.1, 0.0, controls)  # falls from upright and swings through the bottom, ±π
    assert np.abs(np.diff(theta)).max() > 5.0  # written on θ, the label wraps by ~2π
    z = dyn.rollout(torch.tensor(on_circle(np.array(0.1), np.array(0.0))), torch.zeros(60, 1, dtype=torch.float64), torch.tensor([LENGTH], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(z, on_circle(theta, rate), atol=1e-9)
    labels = z[:, :2]
    assert np.abs(np.diff(labels, axis=0)).max() <= DT * np.abs(rate).max() + 1e-9  # |Δ(sin, cos)| ≤ |Δθ|


def test_a_state_off_the_circle_steps_as_its_direction_does() -> None:
    """The filter's sigma points leave the circle; atan2 reads the angle of their direction, and the next state is on it."""
    dyn = SymbolicDynamics.from_model(pendulum_model())
    rho = torch.tensor([LENGTH], dtype=torch.float64)
    z = torch.tensor(on_circle(np.array([2.0, -3.0]), np.array([1.0, -0.5])))
    u = torch.tensor([[0.3], [-0.2]], dtype=torch.float64)
    stretched = z.clone()
    stretched[:, :2] *= torch.tensor([[1.7], [0.6]], dtype=torch.float64)
    nxt = dyn(stretched, u, rho)
    torch.testing.assert_close(nxt, dyn(z, u, rho))
    torch.testing.assert_close(nxt[:, 0] ** 2 + nxt[:, 1] ** 2, torch.ones(2, dtype=torch.float64))


def test_a_model_written_with_the_recipe_passes_the_model_checks() -> None:
    failed = [r.line() for r in run_checks(Subject(pendulum_model())) if r.failed]
    assert not failed, failed
