"""States and random actions that cover what the tethered-mass task visits.

Offline data collection rolls these through the core's SymbolicDynamics, with ρ drawn anew per trajectory
anywhere in the parameter box, and renders every state, so the samplers decide what the CNN ever sees. A frame
whose cart or mass is outside the camera's view teaches the CNN nothing (y cannot be seen there); at ~7% of the
frames such frames dominated the ensemble's validation RMSE. The actions are open-loop and ρ is drawn after
them, so they must keep the view for a cart-pole of 0.35 kg (20 N flings it 57 m/s²) as well as one of 6.5 kg:
a feedback leash closed at nominal ρ cannot (its braking impulses throw the light cart out the other side).
So each candidate, an initial state and a weak Ornstein–Uhlenbeck force, is rolled out at nominal ρ and at the
box's corners and redrawn unless cart and mass stay in view, with margins for their drawn size, at all of them.
Coverage comes from the initial states (cart anywhere on the slider, any angle and length) and 1 s of swing.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np
import torch

from lvspc_core.contracts.specs import Parameter

from lvspc_cartpole.camera import FRONT_VIEW
from lvspc_cartpole.dynamics import PARAMETERS, RAIL_Y

#: The batched torch dynamics the view check steps: ``(z [..., n], u [..., 1], rho [..., p]) → z' [..., n]``
#: (the model's :class:`~lvspc_core.symbolic.SymbolicDynamics`, handed in by :mod:`lvspc_cartpole.model`, which
#: is built from this module and so cannot be imported by it).
TorchDynamics = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
#: A state sampler ``(rng, count) → z [count, n]`` whose first three entries are cart x, mass x, mass y: the
#: hook another model of the same scene (same positions, other velocities) samples its rollouts through.
StateSampler = Callable[[np.random.Generator, int], np.ndarray]

#: Cart travel of the tether env's slider (joint limits).
CART_RANGE = 1.2
#: Pole lengths the data covers: a 1 m tether, shorter when slack, slightly longer when it stretches.
LENGTH_RANGE = (0.7, 1.3)
#: Cart speeds (m/s) and angular speeds (rad/s) of initial states: what swinging a 1 m tether by hand
#: with a 20 N slider reaches in about a second.
CART_SPEED = 1.5
ANGULAR_SPEED = 4.0
#: Distances (m) every frame of an accepted rollout keeps from the view's edges: the renderer draws masses of
#: radius up to 0.14 m and carts of half-width up to 0.2 m, so their centres this far in show (almost) whole.
MASS_MARGIN = 0.1
CART_MARGIN = 0.2
#: Redraw rounds before the longest-in-view rejected candidates fill what is left: only reached by horizons
#: of 2 s and more (1% accepted at 2 s, 11% at collection's 1 s), where few open-loop forces keep every ρ
#: of the box in view.
MAX_ROUNDS = 4
#: Range of the per-trajectory amplitude of the random force (normalised command). The 0.35 kg corner
#: accelerates 57 m/s² per unit, so only forces that small and averaging out keep it in view (with the old
#: amplitudes of 0.2–1 plus a leash, 3.6% of candidates passed; with these, 11%); at nominal ρ (13 m/s² per
#: unit) they still push the cart and excite the swing.
FORCE_SIGMA = (0.02, 0.2)
#: Range of the per-trajectory correlation of consecutive commands (smooth, not white, forces).
FORCE_CORRELATION = (0.5, 0.95)


def states_from_angles(
    x_cart: np.ndarray, theta: np.ndarray, length: np.ndarray, v_cart: np.ndarray, omega: np.ndarray
) -> np.ndarray:
    """``z [..., 5]`` from cart position, angle from the downward vertical, length and velocities."""
    x_mass = x_cart + length * np.sin(theta)
    y_mass = RAIL_Y - length * np.cos(theta)
    return np.stack([x_cart, x_mass, y_mass, v_cart, omega], axis=-1)


def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` states: cart anywhere on the slider's travel, pole at any angle, moderate velocities."""
    return states_from_angles(
        rng.uniform(-CART_RANGE, CART_RANGE, count),
        rng.uniform(-np.pi, np.pi, count),
        rng.uniform(*LENGTH_RANGE, count),
        rng.uniform(-CART_SPEED, CART_SPEED, count),
        rng.uniform(-ANGULAR_SPEED, ANGULAR_SPEED, count),
    )


def sample_visible_states(
    rng: np.random.Generator, count: int, margin: float = 0.1, sample: StateSampler = sample_states
) -> np.ndarray:
    """States of ``sample`` (:func:`sample_states` by default), redrawn until the mass is inside the camera's view."""
    out: np.ndarray | None = None
    while out is None or len(out) < count:
        z = sample(rng, 2 * (count - (0 if out is None else len(out))) + 8)
        z = z[FRONT_VIEW.contains(z[:, 1], z[:, 2], margin)]
        out = z if out is None else np.concatenate([out, z])
    return out[:count]


def check_parameters(parameters: Sequence[Parameter] = PARAMETERS) -> np.ndarray:
    """ρ ``[1 + 2^p, p]`` (``[9, 3]`` for the cart-pole) at which candidate actions must keep the view: nominal,
    then the corners of the box of ``parameters``.

    The corners hold the extremes of the cart's travel under a force and a swing (its response to both scales
    with 1/(m_c + m_p sin²θ); damping only slows the swing): checked there, draws inside the box stay in view
    too (``tests/test_cartpole_sampling.py`` measures it under uniform ρ).
    """
    nominal = np.array([p.nominal for p in parameters])
    corners = np.array(list(itertools.product(*((p.lower, p.upper) for p in parameters))))
    return np.vstack([nominal, corners])


def frames_in_view(states: np.ndarray) -> np.ndarray:
    """Whether cart and mass of states ``[..., 5]`` are in view, :data:`CART_MARGIN`/:data:`MASS_MARGIN` inside."""
    cart = FRONT_VIEW.contains(states[..., 0], np.full(states.shape[:-1], RAIL_Y), CART_MARGIN)
    return cart & FRONT_VIEW.contains(states[..., 1], states[..., 2], MASS_MARGIN)


def _candidates(
    rng: np.random.Generator, count: int, steps: int, dynamics: TorchDynamics, sample: StateSampler, rho: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Proposals ``z0 [count, n]``, ``u [count, steps, 1]`` and, per proposal, how many of its first frames
    stay in view at every ρ of ``rho`` (``steps`` when all do)."""
    z0 = sample_visible_states(rng, count, MASS_MARGIN, sample)
    sigma = rng.uniform(*FORCE_SIGMA, count)
    corr = rng.uniform(*FORCE_CORRELATION, count)
    noise = rng.standard_normal((steps, count))
    xi = np.empty((steps, count))
    xi[0] = sigma * noise[0]
    for t in range(1, steps):
        xi[t] = corr * xi[t - 1] + np.sqrt(1.0 - corr**2) * sigma * noise[t]
    u = np.clip(xi.T, -1.0, 1.0)[..., None]

    return z0, u, _frames_kept(z0, u, rho, dynamics)


def _frames_kept(z0: np.ndarray, u: np.ndarray, rho: np.ndarray, dynamics: TorchDynamics) -> np.ndarray:
    """Per proposal, how many first frames stay in view at every ρ of ``rho [K, p]``, stepped by ``dynamics``.

    One batch over (ρ, proposal), stepped exactly as collection rolls out (float64, frames z_0 … z_{steps−1});
    a proposal leaves the batch at its first frame out of view, so long horizons cost little more. The cost is
    mostly per torch op (~700 per step), not per proposal: one large batch beats several small ones.
    """
    count, steps = u.shape[:2]
    rho_t = torch.from_numpy(rho)[:, None, :]
    kept = np.full(count, steps)
    alive = np.arange(count)
    n, p = z0.shape[-1], rho.shape[-1]
    z = torch.from_numpy(z0).expand(len(rho), count, n)
    with torch.no_grad():
        for t in range(steps):
            ok = frames_in_view(z.numpy()).all(0)
            kept[alive[~ok]] = t
            alive, z = alive[ok], z[:, torch.from_numpy(ok)]
            if t + 1 == steps or len(alive) == 0:
                break
            u_t = torch.from_numpy(u[alive, t]).expand(len(rho), len(alive), 1)
            z = dynamics(z, u_t, rho_t.expand(len(rho), len(alive), p))
    return kept


def sample_rollout_inputs(
    rng: np.random.Generator,
    count: int,
    steps: int,
    dynamics: TorchDynamics,
    sample: StateSampler = sample_states,
    parameters: Sequence[Parameter] = PARAMETERS,
) -> tuple[np.ndarray, np.ndarray]:
    """Initial states ``[count, n]`` and smooth random commands ``[count, steps, 1]`` in [−1, 1] whose rollouts
    under ``dynamics`` keep cart and mass in view for ρ anywhere in the parameter box (checked at its corners
    and nominal).

    ``sample`` and ``parameters`` default to the cart-pole's; another model of this scene (its state starting
    with cart x, mass x, mass y) passes its own state sampler, parameter box and dynamics."""
    rho = check_parameters(parameters)
    z0 = np.empty((count, sample(rng, 0).shape[-1]))  # an empty draw: the width, no random numbers spent
    u = np.empty((count, steps, 1))
    filled = 0
    acceptance = 0.1  # a little under the 1 s rate (0.11): one generous round is cheaper than two
    for round_ in range(MAX_ROUNDS):
        need = count - filled
        if need == 0:
            break
        batch = int(1.5 * need / max(acceptance, 0.05)) + 16
        zc, uc, kept = _candidates(rng, batch, steps, dynamics, sample, rho)
        accepted = np.flatnonzero(kept == steps)
        acceptance = len(accepted) / batch
        if round_ + 1 == MAX_ROUNDS and len(accepted) < need:
            accepted = np.argsort(-kept, kind="stable")  # the longest in view first
        take = accepted[:need]
        z0[filled : filled + len(take)] = zc[take]
        u[filled : filled + len(take)] = uc[take]
        filled += len(take)
    return z0, u
