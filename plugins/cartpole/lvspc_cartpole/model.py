"""The cart-pole :class:`~lvspc_core.contracts.specs.SimpleModel` of the tethered-mass experiment (paper, Sec. V-A)."""

from __future__ import annotations

import numpy as np

from lvspc_core.contracts.specs import SimpleModel
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_cartpole import sampling
from lvspc_cartpole.dynamics import CONTROL_NAMES, DT, PARAMETERS, STATE_NAMES, cartpole_dynamics


def make_model() -> SimpleModel:
    """The ``cartpole`` model: y = [p_x_cart, p_x_mass, p_y_mass], normalised force u ∈ [−1, 1]."""

    def sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """:func:`lvspc_cartpole.sampling.sample_rollout_inputs`, its view check stepped by this model's dynamics."""
        return sampling.sample_rollout_inputs(rng, count, steps, SymbolicDynamics.from_model(model))

    model = SimpleModel(
        name="cartpole",
        state_names=STATE_NAMES,
        observation_dim=3,
        control_names=CONTROL_NAMES,
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=PARAMETERS,
        dt=DT,
        dynamics=cartpole_dynamics,
        sample_states=sampling.sample_states,
        sample_rollout_inputs=sample_rollout_inputs,
        # Velocities are unobserved at the first frame; the env starts near rest, swings reach ~±4 rad/s.
        unobserved_initial_std=1.0,
        description=(
            "cart-pole with a point mass on a massless pole whose length is carried by the state; "
            "RK4 over the 0.05 s control period; force = 20 N · u"
        ),
    )
    return model


#: One instance, so SymbolicDynamics' per-model cache is hit by everyone who asks for "cartpole".
CARTPOLE_MODEL = make_model()
