"""The generated torch dynamics equal CasADi's own evaluation, values and derivatives."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lvspc_core.contracts.specs import Parameter, SimpleModel
from lvspc_core.symbolic import SymbolicDynamics, UnsupportedOperation, generate_torch_source


def _pendulum_on_cart(z, u, rho):
    """A nonlinear RK4-integrated model using many operations (sin, cos, atan2, pow, fmax, sqrt, if_else)."""
    dt = 0.05

    def f(x):
        theta, omega = x[1], x[3]
        length = ca.fmax(ca.sqrt(x[0] ** 2 + 1.0), 0.5)
        accel = (u[0] * rho[0] - rho[1] * omega) / length - ca.sin(theta) * ca.cos(theta)
        bump = ca.if_else(x[0] > 0.3, 0.1 * ca.atan2(x[0], 2.0), 0.0)
        return ca.vertcat(x[2], omega, u[0] + bump, accel + ca.tanh(x[2]) ** 3)

    k1 = f(z)
    k2 = f(z + dt / 2 * k1)
    k3 = f(z + dt / 2 * k2)
    k4 = f(z + dt * k3)
    return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _model(dynamics=_pendulum_on_cart, parameters=(Parameter("gain", 1.0, 0.1, 2.0), Parameter("damping", 0.2, 0.0, 1.0))):
    return SimpleModel(
        name="test_pendulum",
        state_names=("x", "theta", "v", "omega"),
        observation_dim=2,
        control_names=("force",),
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=tuple(parameters),
        dt=0.05,
        dynamics=dynamics,
        sample_states=lambda rng, count: rng.normal(size=(count, 4)),
        sample_rollout_inputs=lambda rng, count, steps: (
            rng.normal(size=(count, 4)),
            rng.uniform(-1, 1, size=(count, steps, 1)),
        ),
    )


def _casadi_eval(dyn: SymbolicDynamics, z: np.ndarray, u: np.ndarray, rho: np.ndarray) -> np.ndarray:
    return np.stack([np.asarray(dyn.function(z[i], u[i], rho)).ravel() for i in range(z.shape[0])])


finite = st.floats(-3.0, 3.0, allow_nan=False, width=64)


@settings(max_examples=30, deadline=None)
@given(
    z=arrays(np.float64, (6, 4), elements=finite),
    u=arrays(np.float64, (6, 1), elements=finite),
    rho=arrays(np.float64, (2,), elements=st.floats(0.1, 2.0, width=64)),
)
def test_torch_matches_casadi_float64(z, u, rho):
    dyn = SymbolicDynamics.from_model(_model())
    out = dyn(torch.from_numpy(z), torch.from_numpy(u), torch.from_numpy(rho)).numpy()
    np.testing.assert_allclose(out, _casadi_eval(dyn, z, u, rho), rtol=1e-12, atol=1e-12)


def test_per_sample_parameters_and_leading_dims():
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(0)
    z = torch.from_numpy(rng.normal(size=(3, 5, 4)))
    u = torch.from_numpy(rng.normal(size=(3, 5, 1)))
    rho = torch.from_numpy(rng.uniform(0.2, 1.5, size=(3, 5, 2)))
    out = dyn(z, u, rho)
    assert out.shape == (3, 5, 4)
    for i in range(3):
        ref = _casadi_eval(dyn, z[i].numpy(), u[i].numpy(), rho[i, 0].numpy())
        row0 = out[i, 0].numpy()
        np.testing.assert_allclose(row0, ref[0], rtol=1e-12)


def test_gradients_equal_casadi_jacobian():
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(1)
    z = rng.normal(size=4)
    u = rng.normal(size=1)
    rho = np.array([0.9, 0.3])
    jz, ju, jr = torch.autograd.functional.jacobian(
        lambda a, b, c: dyn(a, b, c), (torch.from_numpy(z), torch.from_numpy(u), torch.from_numpy(rho))
    )
    dz, du, drho = (np.asarray(m) for m in dyn.jacobian_function(z, u, rho))
    np.testing.assert_allclose(jz.numpy(), dz, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ju.numpy(), du, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(jr.numpy(), drho, rtol=1e-10, atol=1e-12)


def test_float32_close_to_float64():
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(2)
    z, u, rho = rng.normal(size=(50, 4)), rng.normal(size=(50, 1)), np.array([1.1, 0.4])
    out32 = dyn(*(torch.tensor(a, dtype=torch.float32) for a in (z, u, rho)))
    assert out32.dtype == torch.float32
    np.testing.assert_allclose(out32.numpy(), _casadi_eval(dyn, z, u, rho), rtol=1e-4, atol=1e-5)


def test_model_without_parameters_and_constant_outputs():
    def drift(z, u, rho):
        assert rho.numel() == 0
        return ca.vertcat(z[0] + 0.1 * u[0], 3.0)  # second entry is a constant

    model = SimpleModel(
        name="no_params",
        state_names=("x", "c"),
        observation_dim=1,
        control_names=("u",),
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=(),
        dt=0.1,
        dynamics=drift,
        sample_states=lambda rng, count: rng.normal(size=(count, 2)),
        sample_rollout_inputs=lambda rng, count, steps: (rng.normal(size=(count, 2)), rng.normal(size=(count, steps, 1))),
    )
    dyn = SymbolicDynamics.from_model(model)
    out = dyn(torch.ones(4, 2, dtype=torch.float64), torch.full((4, 1), 2.0, dtype=torch.float64), torch.zeros(0))
    np.testing.assert_allclose(out.numpy(), [[1.2, 3.0]] * 4)
    np.testing.assert_allclose(np.asarray(dyn.function([1.0, 0.0], [2.0], [])).ravel(), [1.2, 3.0])


def test_rollout_matches_repeated_steps():
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(3)
    z0 = torch.from_numpy(rng.normal(size=(5, 4)))
    us = torch.from_numpy(rng.uniform(-1, 1, size=(5, 7, 1)))
    rho = torch.tensor([1.0, 0.2], dtype=torch.float64)
    traj = dyn.rollout(z0, us, rho)
    assert traj.shape == (5, 8, 4)
    z = z0
    for t in range(7):
        z = dyn(z, us[:, t], rho)
    torch.testing.assert_close(traj[:, -1], z)


def test_wrong_shapes_are_named():
    dyn = SymbolicDynamics.from_model(_model())
    with pytest.raises(ValueError, match=r"expected z\[\.\.\., 4\]"):
        dyn(torch.zeros(3, 5), torch.zeros(3, 1), torch.zeros(2))


def test_unsupported_operation_is_named():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.remainder(x[0], x[1])])
    with pytest.raises(UnsupportedOperation, match="OP_REMAINDER"):
        generate_torch_source(f)


_TORCH_COMPILE_WARNINGS = pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")


@_TORCH_COMPILE_WARNINGS
def test_fused_dynamics_equal_casadi_values_and_derivatives():
    """torch.compile'd dynamics: same values and vector–Jacobian products as CasADi (float64, autograd)."""
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(3)
    z, u, rho = rng.normal(size=(9, 4)), rng.normal(size=(9, 1)), np.array([0.8, 0.25])
    zt = torch.tensor(z, requires_grad=True)
    ut = torch.tensor(u, requires_grad=True)
    out = dyn.fused(zt, ut, torch.tensor(rho))
    np.testing.assert_allclose(out.detach().numpy(), _casadi_eval(dyn, z, u, rho), rtol=1e-12, atol=1e-12)
    v = rng.normal(size=(9, 4))
    gz, gu = torch.autograd.grad(out, (zt, ut), torch.from_numpy(v))
    for i in range(9):
        dz, du, _ = (np.asarray(m) for m in dyn.jacobian_function(z[i], u[i], rho))
        np.testing.assert_allclose(gz[i].numpy(), dz.T @ v[i], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(gu[i].numpy(), du.T @ v[i], rtol=1e-10, atol=1e-12)


@_TORCH_COMPILE_WARNINGS
def test_fused_dynamics_without_a_compiler_warn_once_and_run_eagerly(monkeypatch):
    import dataclasses

    import torch._inductor.config as inductor_config

    monkeypatch.setattr(inductor_config.cpp, "cxx", ("/nonexistent/c++",))
    dyn = SymbolicDynamics.from_model(dataclasses.replace(_model(), name="test_no_compiler"))
    rng = np.random.default_rng(4)
    z, u, rho = (torch.tensor(rng.normal(size=shape), dtype=torch.float32) for shape in ((3, 4), (3, 1), (2,)))
    with pytest.warns(RuntimeWarning, match="compile_dynamics=false") as caught:
        first = dyn.fused(z, u, rho)
    assert "C++ compiler" in str(caught[0].message)
    torch.testing.assert_close(first, dyn(z, u, rho), rtol=0, atol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once only: later calls go straight to the eager function
        torch.testing.assert_close(dyn.fused(z, u, rho), dyn(z, u, rho), rtol=0, atol=0)


@_TORCH_COMPILE_WARNINGS
def test_fused_dynamics_compile_every_input_kind_within_dynamos_recompile_limit(monkeypatch):
    """Each kind of call (dtype, rank, autograd, inference mode) stays compiled, never eager.

    dynamo keeps at most ``recompile_limit`` graphs per code object and silently runs every later kind
    eagerly; a tether sweep's worker needed 9. The limit is set to 1 here, so one shared code object fails.
    """
    import dataclasses

    from torch._dynamo.utils import counters

    import lvspc_core.symbolic as symbolic

    monkeypatch.setattr(symbolic, "_compile", lambda fn: torch.compile(fn, backend="eager", dynamic=True))
    dyn = SymbolicDynamics.from_model(dataclasses.replace(_model(), name="test_kinds"))
    rng = np.random.default_rng(5)
    counters.clear()
    with torch._dynamo.config.patch(recompile_limit=1):
        for dtype in (torch.float32, torch.float64):
            for batch in ((7,), (5, 7), (3, 5, 7)):
                z = torch.tensor(rng.normal(size=(*batch, 4)), dtype=dtype)
                u = torch.tensor(rng.normal(size=(*batch, 1)), dtype=dtype)
                rho = torch.tensor([0.8, 0.25], dtype=dtype)
                with torch.inference_mode():
                    torch.testing.assert_close(dyn.fused(z, u, rho), dyn(z, u, rho), rtol=0, atol=0)
                with torch.no_grad():
                    torch.testing.assert_close(dyn.fused(z, u, rho), dyn(z, u, rho), rtol=0, atol=0)
                zg = z.clone().requires_grad_(True)
                (gf,) = torch.autograd.grad(dyn.fused(zg, u, rho).sum(), zg)
                (ge,) = torch.autograd.grad(dyn(zg, u, rho).sum(), zg)
                torch.testing.assert_close(gf, ge, rtol=0, atol=0)
    limited = [reason for reason in counters["unimplemented"] if "recompile limit" in reason.lower()]
    assert not limited, limited
    assert counters["stats"]["unique_graphs"] >= 18  # 6 shapes × 3 modes, each compiled


def _casadi_rollout(dyn: SymbolicDynamics, z0: np.ndarray, controls: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """One trajectory ``[T+1, n]`` stepped with CasADi's own evaluation."""
    states = [np.asarray(z0, dtype=np.float64)]
    for u in controls:
        states.append(np.asarray(dyn.function(states[-1], u, rho)).ravel())
    return np.stack(states)


def _lead(draw, rank: int) -> tuple[int, ...]:
    return tuple(draw(st.lists(st.sampled_from([1, 2, 3]), min_size=rank, max_size=rank)))


@st.composite
def _broadcastable_leads(draw):
    """Leading shapes of z0, controls and rho that broadcast: each axis of a shared shape, some set to 1 or dropped."""
    full = _lead(draw, draw(st.integers(0, 3)))
    def part():
        keep = draw(st.integers(0, len(full)))  # torch broadcasting aligns trailing axes
        axes = full[len(full) - keep :]
        return tuple(1 if draw(st.booleans()) else a for a in axes)
    return part(), part(), part() if draw(st.booleans()) else None


@settings(max_examples=40, deadline=None)
@given(leads=_broadcastable_leads(), steps=st.integers(0, 3), seed=st.integers(0, 2**16))
def test_rollout_broadcasts_leading_dimensions_like_torch(leads, steps, seed):
    """z0[..., n], controls[..., T, k], rho[p] or rho[..., p] → [broadcast(...), T+1, n], each trajectory CasADi's."""
    z_lead, u_lead, rho_lead = leads
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(seed)
    z0 = rng.normal(size=(*z_lead, 4))
    controls = rng.uniform(-1, 1, size=(*u_lead, steps, 1))
    rho = rng.uniform(0.2, 1.5, size=(2,) if rho_lead is None else (*rho_lead, 2))
    out = dyn.rollout(torch.from_numpy(z0), torch.from_numpy(controls), torch.from_numpy(rho))
    lead = np.broadcast_shapes(z_lead, u_lead, () if rho_lead is None else rho_lead)
    assert out.shape == (*lead, steps + 1, 4)
    z_b = np.broadcast_to(z0, (*lead, 4))
    u_b = np.broadcast_to(controls, (*lead, steps, 1))
    rho_b = np.broadcast_to(rho, (*lead, 2))
    for index in np.ndindex(*lead):
        expected = _casadi_rollout(dyn, z_b[index], u_b[index], rho_b[index])
        np.testing.assert_allclose(out[index].numpy(), expected, rtol=1e-12, atol=1e-12)


def test_rollout_of_one_start_under_many_sequences_and_every_pair():
    """The docstring's examples: z0[n] with controls[K, T, k]; z0[B, 1, n] with controls[K, T, k]."""
    dyn = SymbolicDynamics.from_model(_model())
    rng = np.random.default_rng(4)
    rho = torch.tensor([1.0, 0.2], dtype=torch.float64)
    controls = torch.from_numpy(rng.uniform(-1, 1, size=(5, 3, 1)))
    one = dyn.rollout(torch.from_numpy(rng.normal(size=4)), controls, rho)
    assert one.shape == (5, 4, 4) and torch.equal(one[:, 0], one[:1, 0].expand(5, 4))
    starts = torch.from_numpy(rng.normal(size=(2, 1, 4)))
    pairs = dyn.rollout(starts, controls, rho)
    assert pairs.shape == (2, 5, 4, 4)
    torch.testing.assert_close(pairs[1, 3], dyn.rollout(starts[1, 0], controls[3], rho))
