"""The elastic-pendulum :class:`~lvspc_core.contracts.specs.SimpleModel` of the tethered mass."""

from __future__ import annotations


import numpy as np
from lvspc_core.contracts.specs import SimpleModel

from lvspc_elastic_pendulum import sampling
from lvspc_elastic_pendulum.dynamics import CONTROL_NAMES, DT, PARAMETERS, STATE_NAMES, elastic_pendulum_dynamics


def make_model() -> SimpleModel:
    """The ``elastic_pendulum`` model: y = [p_x_cart, p_x_mass, p_y_mass], normalised force u ∈ [−1, 1]."""

    def sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
        return sampling.sample_rollout_inputs(model, rng, count, steps)

    model = SimpleModel(
        name="elastic_pendulum",
        state_names=STATE_NAMES,
        observation_dim=3,
        control_names=CONTROL_NAMES,
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=PARAMETERS,
        dt=DT,
        dynamics=elastic_pendulum_dynamics,
        sample_states=sampling.sample_states,
        sample_rollout_inputs=sample_rollout_inputs,
        # The unobserved velocities are in m/s; the env starts near rest and swings reach ~4 m/s.
        unobserved_initial_std=1.0,
        description=(
            "cart with a point mass on a one-sided spring (the tether: pulls when stretched past 1 m, never "
            "pushes), k in [1e2, 1e5] N/m; L-stable ROS2 over the 0.05 s control period; force = 20 N · u"
        ),
    )
    return model


#: One instance, so SymbolicDynamics' per-model cache is hit by everyone who asks for "elastic_pendulum".
ELASTIC_PENDULUM_MODEL = make_model()
