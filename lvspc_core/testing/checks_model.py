"""Contract checks for a :class:`~lvspc_core.contracts.specs.SimpleModel`.

The dynamics are written once in CasADi; :class:`lvspc_core.symbolic.SymbolicDynamics` derives the
``casadi.Function`` used by system identification and the batched torch function used by the filter, MPPI and
the GP. These checks make sure both are usable and say the same thing, on states the model itself samples.
"""

from __future__ import annotations

import numpy as np
import torch

from lvspc_core.contracts.specs import SimpleModel
from lvspc_core.testing.registry import check
from lvspc_core.testing.subject import Subject

SEED = 0
COUNT = 16
#: float64 agreement between the CasADi function and the derived torch function.
AGREEMENT_TOL = 1e-9
#: agreement of torch autograd with CasADi's symbolic Jacobian (both exact, up to round-off).
JACOBIAN_TOL = 1e-7
#: one float32 step against float64: ~1000 float32 round-offs (ε ≈ 1.2e-7), far below any modelling error.
FLOAT32_TOL = 1e-4


def _dynamics(model: SimpleModel):  # -> SymbolicDynamics (imported lazily: symbolic pulls in casadi + torch)
    from lvspc_core.symbolic import SymbolicDynamics

    return SymbolicDynamics.from_model(model)


def _inputs(model: SimpleModel, seed: int = SEED, count: int = COUNT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sampled states, controls uniform in the bounds, and parameters: nominal first, then uniform in the box."""
    rng = np.random.default_rng(seed)
    z = np.asarray(model.sample_states(rng, count), dtype=np.float64)
    lo_u, hi_u = np.array(model.control_lower), np.array(model.control_upper)
    u = rng.uniform(lo_u, hi_u, size=(count, model.control_dim))
    u[0], u[1] = lo_u, hi_u
    lo_p, hi_p = model.parameter_bounds
    rho = rng.uniform(lo_p, hi_p, size=(count, model.parameter_dim))
    rho[0] = model.nominal_parameters
    return z, u, rho


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> tuple[bool, float]:
    """Relative agreement; identical non-finite entries agree (finiteness is check_dynamics_finite's job)."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    both = np.isfinite(a) & np.isfinite(b)
    same_special = ~both & ((a == b) | (np.isnan(a) & np.isnan(b)))
    err = np.where(both, np.abs(a - b) / (1.0 + np.abs(np.where(both, b, 0.0))), np.where(same_special, 0.0, np.inf))
    return bool(np.all(err <= tol)), float(np.max(err, initial=0.0))


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


@check("model", quick=True)
def check_model_shapes(subject: Subject[SimpleModel]) -> None:
    """Samplers and both dynamics functions return the documented shapes, for unbatched and batched ρ."""
    model = subject.spec
    n, k, p = model.state_dim, model.control_dim, model.parameter_dim
    rng = np.random.default_rng(SEED)
    z = np.asarray(model.sample_states(rng, 5))
    assert z.shape == (5, n), f"sample_states(rng, 5) returned shape {z.shape}, expected (5, {n})"
    z0, actions = model.sample_rollout_inputs(rng, 3, 7)
    assert np.shape(z0) == (3, n), f"sample_rollout_inputs(rng, 3, 7) initial states {np.shape(z0)}, expected (3, {n})"
    assert np.shape(actions) == (3, 7, k), f"sample_rollout_inputs(rng, 3, 7) actions {np.shape(actions)}, expected (3, 7, {k})"
    dyn = _dynamics(model)
    zs, us, rhos = _inputs(model, count=6)
    out = dyn.function(zs[0], us[0], rhos[0])
    assert np.asarray(out).reshape(-1).shape == (n,), f"casadi f(z, u, rho) has {np.asarray(out).size} entries, expected {n}"
    nominal = _t(model.nominal_parameters)
    for shape in ((6,), (2, 3)):
        zb = _t(zs).reshape(*shape, n)
        ub = _t(us).reshape(*shape, k)
        got = dyn(zb, ub, nominal)
        assert tuple(got.shape) == (*shape, n), f"torch dyn(z{list(zb.shape)}, u, rho[{p}]) gave {list(got.shape)}"
        got = dyn(zb, ub, _t(rhos).reshape(*shape, p))
        assert tuple(got.shape) == (*shape, n), f"torch dyn with batched rho{[*shape, p]} gave {list(got.shape)}"


@check("model", quick=True)
def check_dynamics_finite(subject: Subject[SimpleModel]) -> None:
    """f̂ is finite on sampled states, for controls across their bounds and parameters across their box."""
    model = subject.spec
    dyn = _dynamics(model)
    z, u, rho = _inputs(model, count=64)
    assert np.all(np.isfinite(z)), "sample_states returned non-finite states"
    out = dyn(_t(z), _t(u), _t(rho)).numpy()
    bad = ~np.all(np.isfinite(out), axis=-1)
    assert not bad.any(), (
        f"dynamics are not finite for {int(bad.sum())} of {len(bad)} sampled (z, u, rho), e.g. "
        f"z={z[bad][0].tolist()}, u={u[bad][0].tolist()}, rho={rho[bad][0].tolist()}"
    )


@check("model", quick=True)
def check_casadi_torch_agree(subject: Subject[SimpleModel]) -> None:
    """The CasADi function and the derived batched torch function agree in float64 to 1e-9."""
    model = subject.spec
    dyn = _dynamics(model)
    z, u, rho = _inputs(model)
    expected = np.stack([np.asarray(dyn.function(z[i], u[i], rho[i]), dtype=np.float64).reshape(-1) for i in range(len(z))])
    got = dyn(_t(z), _t(u), _t(rho)).numpy()
    ok, err = _close(got, expected, AGREEMENT_TOL)
    assert ok, f"torch and CasADi dynamics differ by up to {err:.3g} (relative), more than {AGREEMENT_TOL}"


@check("model")
def check_torch_gradients_match_jacobian(subject: Subject[SimpleModel]) -> None:
    """Torch autograd through the dynamics equals CasADi's symbolic Jacobian w.r.t. z, u and ρ."""
    model = subject.spec
    dyn = _dynamics(model)
    z, u, rho = _inputs(model, count=8)
    defined = np.all(np.isfinite(dyn(_t(z), _t(u), _t(rho)).detach().numpy()), axis=-1)
    assert defined.any(), "the dynamics are not finite at any sampled point: no Jacobian to compare"
    for i in np.flatnonzero(defined)[:4]:  # where f itself is not finite, neither is a derivative to compare
        expected = [np.asarray(j, dtype=np.float64) for j in dyn.jacobian_function(z[i], u[i], rho[i])]
        got = torch.autograd.functional.jacobian(lambda a, b, c: dyn(a, b, c), (_t(z[i]), _t(u[i]), _t(rho[i])))
        for name, g, e in zip(("z", "u", "rho"), got, expected):
            g = g.numpy().reshape(e.shape)
            ok, err = _close(g, e, JACOBIAN_TOL)
            assert ok, f"d f / d {name}: torch autograd and CasADi's Jacobian differ by up to {err:.3g} at sample {i}"


@check("model")
def check_dynamics_float32(subject: Subject[SimpleModel]) -> None:
    """In float32 (the online loop's default) one step stays within float32 round-off of the float64 step.

    A formula that cancels large terms loses the state in float32; MPPI and the filter would then see
    dynamics that the float64 system identification never fitted.
    """
    model = subject.spec
    dyn = _dynamics(model)
    z, u, rho = _inputs(model, count=64)
    exact = dyn(_t(z), _t(u), _t(rho)).numpy()
    single = dyn(*(torch.as_tensor(a, dtype=torch.float32) for a in (z, u, rho)))
    assert single.dtype == torch.float32, f"float32 inputs gave {single.dtype} states"
    ok, err = _close(single.double().numpy(), exact, FLOAT32_TOL)
    assert ok, f"one float32 step differs from the float64 step by up to {err:.3g} (relative), more than {FLOAT32_TOL}"


@check("model", quick=True)
def check_observation_selects_y(subject: Subject[SimpleModel]) -> None:
    """C = [I_m 0]: the observation matrix picks the first m state entries."""
    model = subject.spec
    n, m = model.state_dim, model.observation_dim
    c = np.asarray(model.observation_matrix)
    assert c.shape == (m, n), f"observation_matrix has shape {c.shape}, expected ({m}, {n})"
    z = np.asarray(model.sample_states(np.random.default_rng(SEED), COUNT), dtype=np.float64)
    np.testing.assert_allclose(z @ c.T, z[:, :m], atol=1e-12, err_msg="C z is not z[..., :m]")


@check("model", quick=True)
def check_parameters_within_bounds(subject: Subject[SimpleModel]) -> None:
    """Nominal ρ lies inside the box system identification searches, and the arrays match the parameters."""
    model = subject.spec
    p = model.parameter_dim
    nominal = np.asarray(model.nominal_parameters)
    lo, hi = (np.asarray(b) for b in model.parameter_bounds)
    assert nominal.shape == lo.shape == hi.shape == (p,), f"nominal/bounds shapes {nominal.shape}, {lo.shape}, {hi.shape}, expected ({p},)"
    outside = [par.name for par, x, a, b in zip(model.parameters, nominal, lo, hi) if not a <= x <= b]
    assert not outside, f"nominal values outside their bounds: {outside}"


@check("model")
def check_parameters_affect_dynamics(subject: Subject[SimpleModel]) -> None:
    """Every parameter changes f̂ somewhere on sampled states, or system identification could not learn it."""
    model = subject.spec
    dyn = _dynamics(model)
    z, u, rho = _inputs(model)
    influence = np.zeros(model.parameter_dim)
    for i in range(len(z)):
        _, _, d_rho = dyn.jacobian_function(z[i], u[i], rho[i])
        influence = np.fmax(influence, np.nanmax(np.abs(np.asarray(d_rho, dtype=np.float64)), axis=0, initial=0.0))
    dead = [par.name for par, g in zip(model.parameters, influence) if not g > 0]
    assert not dead, f"the dynamics do not depend on parameters {dead} at any sampled (z, u, rho)"


@check("model", quick=True)
def check_controls_bounded(subject: Subject[SimpleModel]) -> None:
    """Control bounds are finite (MPPI samples within them) and sampled rollout actions respect them."""
    model = subject.spec
    lo, hi = np.array(model.control_lower), np.array(model.control_upper)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)), f"control bounds must be finite, got {lo}, {hi}"
    _, actions = model.sample_rollout_inputs(np.random.default_rng(SEED), 8, 10)
    actions = np.asarray(actions)
    outside = (actions < lo) | (actions > hi)
    assert not outside.any(), (
        f"{int(outside.sum())} sampled rollout actions lie outside the control bounds [{lo}, {hi}], "
        f"e.g. {actions[outside][:3].tolist()}"
    )


@check("model")
def check_model_deterministic(subject: Subject[SimpleModel]) -> None:
    """Same seed → same sampled states and rollout inputs; the dynamics return the same values twice."""
    model = subject.spec
    a = np.asarray(model.sample_states(np.random.default_rng(7), COUNT))
    b = np.asarray(model.sample_states(np.random.default_rng(7), COUNT))
    assert np.array_equal(a, b), "sample_states(rng) differs for two generators with the same seed"
    a0, au = model.sample_rollout_inputs(np.random.default_rng(7), 4, 5)
    b0, bu = model.sample_rollout_inputs(np.random.default_rng(7), 4, 5)
    assert np.array_equal(a0, b0) and np.array_equal(au, bu), "sample_rollout_inputs(rng) differs for the same seed"
    dyn = _dynamics(model)
    z, u, rho = _inputs(model)
    first, second = dyn(_t(z), _t(u), _t(rho)).numpy(), dyn(_t(z), _t(u), _t(rho)).numpy()
    assert np.array_equal(first, second, equal_nan=True), "the dynamics returned different values for the same inputs"
