"""The contract suite can fail: every check fails on a component broken the way it targets, and only there.

Each case below takes a correct toy (``lvspc_core.testing.toys``) and breaks one thing. The test asserts that
the target check FAILs and that the set of failing checks is exactly the target plus the co-failures listed
(almost always none), so a check that silently stopped testing anything, or one that fires on everything,
is caught. The toys themselves pass every check.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi
import numpy as np
import pytest
import torch

from lvspc_core import symbolic
from lvspc_core.contracts.specs import EnvSpec, RendererSpec, SimpleModel, Spec, TaskCostSpec, TaskTerms
from lvspc_core.testing import CheckResult, ContractError, Subject, check_plugin, checks_for, run_checks
from lvspc_core.testing import toys
from lvspc_core.testing.toys import (
    TOY_DT,
    ToyDotRenderer,
    ToyTrackCost,
    ToyTrackEnv,
    toy_cost_spec,
    toy_env_spec,
    toy_model,
    toy_renderer_spec,
)

MODEL = toy_model()


def subject(spec: Spec) -> Subject:
    return Subject(spec, model=MODEL, env=toy_env_spec())


def failing(spec: Spec) -> set[str]:
    return {r.check for r in run_checks(subject(spec)) if r.failed}


# --------------------------------------------------------------------------------------------- broken models


def _model(**changes: Any) -> SimpleModel:
    return dataclasses.replace(MODEL, **changes)


def _actions_without_control_axis(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    z0, actions = toys.toy_sample_rollout_inputs(rng, count, steps)
    return z0, actions[..., 0]


def _nan_for_negative_x(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
    out = toys.toy_dynamics(z, u, rho)
    return casadi.vertcat(out[0], out[1] + 1e-3 * casadi.sqrt(z[0]))


def _cancels_in_float32(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
    """2e6 (1 − cos(1e-3 u)) is u² in float64 but off by ~10 % in float32 (1 − cos cancels)."""
    push = 2e6 * (1 - casadi.cos(1e-3 * u[0])) - u[0] ** 2 + u[0]
    v_next = z[1] + TOY_DT * (push / rho[0] - rho[1] * z[1])
    return casadi.vertcat(z[0] + TOY_DT * v_next, v_next)


def _ignores_damping(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
    v_next = z[1] + TOY_DT * (u[0] / rho[0] - 0.1 * z[1])
    return casadi.vertcat(z[0] + TOY_DT * v_next, v_next)


def _pushes_too_hard(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    return toys.toy_sample_states(rng, count), rng.uniform(-2.0, 2.0, size=(count, steps, 1))


def _global_rng_states(rng: np.random.Generator, count: int) -> np.ndarray:
    return np.stack([np.random.uniform(-1.5, 1.5, count), np.random.uniform(-2, 2, count)], axis=-1)


class _ObservesVelocity(SimpleModel):
    """C picks the last state entry instead of the first m."""

    @property
    def observation_matrix(self) -> np.ndarray:
        c = np.zeros((self.observation_dim, self.state_dim))
        c[:, -self.observation_dim :] = np.eye(self.observation_dim)
        return c


def _observes_velocity() -> SimpleModel:
    return _ObservesVelocity(**{f.name: getattr(MODEL, f.name) for f in dataclasses.fields(MODEL)})


def _nominal_outside_bounds() -> SimpleModel:
    model = _model(parameters=tuple(dataclasses.replace(p) for p in MODEL.parameters))
    object.__setattr__(model.parameters[0], "nominal", 5.0)  # bypasses Parameter's own validation
    return model


# --------------------------------------------------------------------------------------------- broken renderers


class _Float64Renderer(ToyDotRenderer):
    def render(self, states, appearance):
        return super().render(states, appearance).astype(np.float64)


class _BatchNormalisedRenderer(ToyDotRenderer):
    def render(self, states, appearance):
        img = super().render(states, appearance)
        return (img / img.max()).astype(np.float32)


class _GlobalNoiseRenderer(ToyDotRenderer):
    def sample_appearance(self, rng, count):
        out = super().sample_appearance(rng, count)
        out["noise"] = np.random.normal(0.0, 0.02, size=out["noise"].shape)
        return out


class _FixedLookRenderer(ToyDotRenderer):
    def sample_appearance(self, rng, count):
        return {
            "radius": np.full(count, 0.3),
            "brightness": np.full(count, 0.9),
            "background": np.full(count, 0.1),
            "noise": np.zeros((count, *self.image_spec.shape)),
        }


class _StateBlindRenderer(ToyDotRenderer):
    def render(self, states, appearance):
        return super().render(np.zeros_like(np.asarray(states)), appearance)


def _renderer(factory: Callable[[], Any]) -> RendererSpec:
    return dataclasses.replace(toy_renderer_spec(), factory=factory)


# --------------------------------------------------------------------------------------------- broken envs


class _RewardIsCost(ToyTrackEnv):
    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, -reward, terminated, truncated, info


class _Float64Observations(ToyTrackEnv):
    def _observe(self):
        return super()._observe().astype(np.float64)


class _UnseededReset(ToyTrackEnv):
    def reset(self, *, seed=None, options=None):
        return super().reset(seed=None, options=options)


class _NoClipping(ToyTrackEnv):
    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(1)
        x, v = self._state
        v = v + TOY_DT * (a[0] / toys.TRUE_MASS - toys.TRUE_DAMPING * v)
        self._state = np.array([x + TOY_DT * v, v])
        self._steps += 1
        info = self._info()
        return self._observe(), -float(info["env_cost"]), bool(info["failed"]), self._steps >= self.max_steps, info


class _NoEvents(ToyTrackEnv):
    def _info(self):
        info = super()._info()
        del info["events"]
        return info


class _DriftingTasks(ToyTrackEnv):
    """The first task is stable, but the list grows a new random task on every call."""

    def test_tasks(self):
        self._calls = getattr(self, "_calls", 0) + 1
        return [*super().test_tasks()[:1], {"goal": [0.1 * self._calls], "start": [0.0, 0.0]}]


class _CloseOnce(ToyTrackEnv):
    def close(self):
        if self._closed:
            raise RuntimeError("already closed")
        super().close()


def _env(factory: Callable[[], Any]) -> EnvSpec:
    return dataclasses.replace(toy_env_spec(), factory=factory)


# --------------------------------------------------------------------------------------------- broken costs


class _TermKeepsNoStepAxis(ToyTrackCost):
    def task_terms(self, z):
        return TaskTerms(gated={"goal": super().task_terms(z).gated["goal"].sum(dim=-1)})


class _NamesItsTermUncertainty(ToyTrackCost):
    """Supplies its own 'uncertainty' term, which the core adds (and which the task cannot see σ for)."""

    def task_terms(self, z):
        return TaskTerms(gated=super().task_terms(z).gated, ungated={"uncertainty": z[..., 1].abs()})


class _SpeedRootCost(ToyTrackCost):
    def task_terms(self, z):
        return TaskTerms(gated=super().task_terms(z).gated, ungated={"speed": torch.sqrt(z[..., 1])})


class _BatchCentredCost(ToyTrackCost):
    def task_terms(self, z):
        goal = super().task_terms(z).gated["goal"]
        return TaskTerms(gated={"goal": goal - goal.mean(dim=0, keepdim=True)})


class _GoalStateOutsideGoal(ToyTrackCost):
    """Its goal_state misses the goal region (so δ_g could never be tested against it)."""

    def goal_state(self):
        return super().goal_state() + 1.0


class _ReachedLingers(ToyTrackCost):
    """reached stays True after a visit (a memory inside reached: δ_g would then hide nothing it should not,
    but reached no longer says where the goal region is)."""

    def reached(self, z):
        return torch.cumsum(super().reached(z).to(torch.int32), dim=-1) > 0


class _AlwaysFloat64(ToyTrackCost):
    """Ignores the dtype it is built for: its terms come out in float64 (e.g. a float64 constant table)."""

    def task_terms(self, z):
        return TaskTerms(gated={name: value.double() for name, value in super().task_terms(z).gated.items()})


def _cost(factory: Callable[..., Any]) -> TaskCostSpec:
    return dataclasses.replace(toy_cost_spec(), factory=factory)


# --------------------------------------------------------------------------------------------- the matrix


@dataclass(frozen=True)
class Broken:
    check: str
    build: Callable[[], Spec]
    also: frozenset[str] = field(default_factory=frozenset)


BROKEN: dict[str, Broken] = {
    "actions_lack_control_axis": Broken("check_model_shapes", lambda: _model(sample_rollout_inputs=_actions_without_control_axis)),
    "nan_dynamics": Broken("check_dynamics_finite", lambda: _model(dynamics=_nan_for_negative_x)),
    "cancels_in_float32": Broken("check_dynamics_float32", lambda: _model(dynamics=_cancels_in_float32)),
    "observes_velocity": Broken("check_observation_selects_y", _observes_velocity),
    "nominal_outside_bounds": Broken("check_parameters_within_bounds", _nominal_outside_bounds),
    "dead_parameter": Broken("check_parameters_affect_dynamics", lambda: _model(dynamics=_ignores_damping)),
    "rollout_actions_out_of_bounds": Broken("check_controls_bounded", lambda: _model(sample_rollout_inputs=_pushes_too_hard)),
    "global_rng_states": Broken("check_model_deterministic", lambda: _model(sample_states=_global_rng_states)),
    "float64_images": Broken("check_renderer_image_spec", lambda: _renderer(_Float64Renderer)),
    "batch_normalised_images": Broken("check_renderer_batch_matches_single", lambda: _renderer(_BatchNormalisedRenderer)),
    "global_rng_appearance": Broken("check_renderer_seeded", lambda: _renderer(_GlobalNoiseRenderer)),
    "fixed_appearance": Broken("check_renderer_randomizes_appearance", lambda: _renderer(_FixedLookRenderer)),
    "state_blind_renderer": Broken("check_renderer_states_differ", lambda: _renderer(_StateBlindRenderer)),
    "reward_is_cost": Broken("check_env_api", lambda: _env(_RewardIsCost)),
    "float64_observations": Broken("check_env_observation_spec", lambda: _env(_Float64Observations)),
    "unseeded_reset": Broken("check_env_seeded_determinism", lambda: _env(_UnseededReset)),
    "no_clipping": Broken("check_env_action_clipping", lambda: _env(_NoClipping)),
    "info_lacks_events": Broken("check_env_info_keys", lambda: _env(_NoEvents)),
    "drifting_tasks": Broken("check_env_test_tasks", lambda: _env(_DriftingTasks)),
    "close_once_only": Broken("check_env_close_twice", lambda: _env(_CloseOnce)),
    "term_lacks_step_axis": Broken("check_cost_shapes", lambda: _cost(_TermKeepsNoStepAxis)),
    "task_term_named_uncertainty": Broken("check_cost_shapes", lambda: _cost(_NamesItsTermUncertainty)),
    "sigma_entry_outside_state": Broken("check_cost_shapes", lambda: dataclasses.replace(toy_cost_spec(), sigma_entries=(2,))),
    "nan_speed_term": Broken("check_cost_finite", lambda: _cost(_SpeedRootCost)),
    "batch_centred_cost": Broken("check_cost_batch_independent", lambda: _cost(_BatchCentredCost)),
    "goal_state_outside_goal": Broken("check_cost_reached", lambda: _cost(_GoalStateOutsideGoal)),
    "reached_lingers": Broken("check_cost_reached", lambda: _cost(_ReachedLingers)),
    "always_float64": Broken("check_cost_float32", lambda: _cost(_AlwaysFloat64)),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_each_check_fails_only_on_its_breakage(case: str) -> None:
    broken = BROKEN[case]
    assert failing(broken.build()) == {broken.check} | broken.also


@pytest.mark.parametrize(
    "spec", [toy_model(), toy_renderer_spec(), toy_env_spec(), toy_cost_spec()], ids=lambda s: s.name
)
def test_toys_pass_every_check(spec: Spec) -> None:
    results = run_checks(subject(spec))
    assert [r.line() for r in results if r.status != "PASS"] == []
    assert len(results) == len(checks_for(subject(spec).kind))


def test_every_check_has_a_breakage() -> None:
    """Adding a check without a component that makes it fail is not allowed."""
    targeted = {b.check for b in BROKEN.values()} | DERIVATION_CHECKS
    every = {c.__name__ for kind in ("model", "renderer", "env", "cost") for c in checks_for(kind)}
    assert every - targeted == set()


# --------------------------------------------------------------------------------------------- derivation checks

DERIVATION_CHECKS = {"check_casadi_torch_agree", "check_torch_gradients_match_jacobian"}


class _SkewedDynamics:
    """Wraps the real SymbolicDynamics, corrupting either the torch value or only its gradient."""

    def __init__(self, inner: symbolic.SymbolicDynamics, mode: str) -> None:
        self.inner, self.mode = inner, mode
        self.function, self.jacobian_function = inner.function, inner.jacobian_function

    def __call__(self, z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
        out = self.inner(z, u, rho)
        if self.mode == "value":
            return out + 1e-6
        return out + 0.1 * (z - z.detach())  # same value, wrong d/dz


@pytest.mark.parametrize(("mode", "check"), [("value", "check_casadi_torch_agree"), ("gradient", "check_torch_gradients_match_jacobian")])
def test_derivation_checks_catch_a_wrong_torch_function(monkeypatch: pytest.MonkeyPatch, mode: str, check: str) -> None:
    real = symbolic.SymbolicDynamics.from_model
    monkeypatch.setattr(symbolic.SymbolicDynamics, "from_model", classmethod(lambda cls, m: _SkewedDynamics(real(m), mode)))
    assert failing(toy_model()) == {check}


# --------------------------------------------------------------------------------------------- the three ways in


def test_check_plugin_on_a_plugin_object_checks_every_component_and_pairing() -> None:
    results = check_plugin(toys.TOY_PLUGIN)
    assert all(isinstance(r, CheckResult) for r in results)
    assert {r.kind for r in results} == {"model", "renderer", "env", "cost", "pairing"}
    assert not [r.line() for r in results if r.failed]
    pairing = next(r for r in results if r.check == "check_pairing")
    assert "toy_dot" in pairing.message and "toy_track-v0/toy_integrator" in pairing.message


def test_check_plugin_on_a_spec_takes_companions_from_a_registry(toy_registry) -> None:
    results = check_plugin(toy_registry.get("cost", "toy_track/toy_integrator"), registry=toy_registry)
    assert [r.id for r in results] == [f"toy_track_toy_integrator-{c.__name__}" for c in checks_for("cost")]
    assert all(r.status == "PASS" for r in results)


def test_check_plugin_needs_the_companions_it_cannot_find() -> None:
    with pytest.raises(ValueError, match="needs its model"):
        check_plugin(toy_renderer_spec())
    with pytest.raises(ValueError, match="needs a task"):
        check_plugin(toy_cost_spec(), model=MODEL)
    assert all(not r.failed for r in check_plugin(toy_cost_spec(), model=MODEL, task={"goal": [0.5], "start": [0, 0]}))


def test_check_plugin_raises_or_reports_and_honours_expected_failures() -> None:
    broken = _env(_CloseOnce)
    results = check_plugin(broken)
    assert [r.id for r in results if r.failed] == ["toy_track-check_env_close_twice"]
    with pytest.raises(ContractError, match="check_env_close_twice"):
        check_plugin(broken, raise_on_failure=True)
    declared = check_plugin(broken, xfail={"toy_track-check_env_close_twice": "known"}, raise_on_failure=True)
    assert {r.check: r.status for r in declared}["check_env_close_twice"] == "XFAIL"
    by_name = check_plugin(toy_env_spec(), xfail={"check_env_close_twice": "not really broken"})
    assert {r.check: r.status for r in by_name}["check_env_close_twice"] == "XPASS"
    only = check_plugin(toy_env_spec(), select="determinism")
    assert [r.check for r in only] == ["check_env_seeded_determinism"]


def test_a_crashing_check_is_a_failure_that_names_the_exception() -> None:
    class Exploding(ToyTrackEnv):
        def test_tasks(self):
            raise KeyError("goal")

    result = next(r for r in check_plugin(_env(Exploding)) if r.check == "check_env_test_tasks")
    assert result.failed and "KeyError" in result.message


def test_clipping_check_is_inconclusive_not_failing_on_a_nondeterministic_env() -> None:
    result = next(r for r in check_plugin(_env(_UnseededReset)) if r.check == "check_env_action_clipping")
    assert result.status == "PASS" and "inconclusive" in result.message


PLUGIN_TEST = """
from lvspc_core.testing import parametrize_with_checks
from lvspc_core.testing.toys import ToyPlugin, toy_cost_spec, toy_env_spec, toy_model, toy_renderer_spec

MODEL = toy_model()

@parametrize_with_checks(
    [MODEL, (toy_renderer_spec(), MODEL), toy_env_spec(), (toy_cost_spec(), MODEL, toy_env_spec())],
    xfail={"toy_track-check_env_close_twice": "declared for the test"},
)
def test_contract(subject, check):
    check(subject)

def test_isolated_registry(lvspc_registry):
    registry = lvspc_registry(ToyPlugin())
    assert registry.names("model") == ["toy_integrator"]
    assert registry.renderer_for("toy_integrator", "toy_track").name == "toy_dot"
"""


def _pytest(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "test_plugin_contract.py").write_text(textwrap.dedent(PLUGIN_TEST))
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rA", "--rootdir", str(tmp_path), *args, str(tmp_path)],
        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300,
    )


@pytest.mark.slow
def test_parametrize_with_checks_and_the_fixture_in_a_plugins_own_pytest_file(tmp_path: Path) -> None:
    """What a plugin's tests/ does: one test per (component, check), addressable with -k; the pytest11 fixture."""
    everything = _pytest(tmp_path)
    assert everything.returncode == 0, everything.stdout + everything.stderr
    total = sum(len(checks_for(k)) for k in ("model", "renderer", "env", "cost"))
    assert f"{total} passed, 1 xpassed" in everything.stdout  # total - 1 checks + the fixture test; 1 declared xfail
    assert "test_contract[toy_integrator-check_dynamics_finite]" in everything.stdout
    assert "test_contract[toy_track_toy_integrator-check_cost_reached]" in everything.stdout
    assert "XPASS test_plugin_contract.py::test_contract[toy_track-check_env_close_twice]" in everything.stdout


def test_check_registry_without_names_checks_everything_and_each_costed_pair(toy_registry) -> None:
    from lvspc_core.testing import check_registry

    results = check_registry(toy_registry)
    expected = sum(len(checks_for(k)) for k in ("model", "renderer", "env", "cost")) + 2  # + env/renderer + pairing
    assert len(results) == expected and len({r.id for r in results}) == expected
    assert all(r.status == "PASS" for r in results)


def test_selecting_checks_by_name_still_reaches_the_pairs_renderer_and_cost(toy_registry) -> None:
    """``lvspc check MODEL ENV -k float32`` runs the cost's float32 check too, not only the model's."""
    from lvspc_core.testing import check_registry

    cost = toy_cost_spec()
    ids = [r.id for r in check_registry(toy_registry, [cost.model, cost.env], select="float32")]
    assert ids == [f"{cost.model}-check_dynamics_float32", f"{cost.env}_{cost.model}-check_cost_float32"]


def test_registry_checks_fail_without_a_matching_renderer_and_honour_expected_failures() -> None:
    import dataclasses as dc

    from lvspc_core import hookimpl
    from lvspc_core.contracts.registry import Provider, load_plugins
    from lvspc_core.testing import check_registry

    class SideCamera:
        @hookimpl
        def lvspc_register_envs(self):
            return [dc.replace(toy_env_spec(), name="side_track", camera="side")]

    registry = load_plugins(entry_points=[], extra=[(toys.ToyPlugin(), Provider("toy", "t", "0", "t")), (SideCamera(), Provider("s", "s", "0", "s"))])
    results = {r.id: r for r in check_registry(registry, ["toy_integrator", "side_track"])}
    assert results["side_track-check_env_has_renderer"].failed
    assert results["side_track_toy_integrator-check_pairing"].failed
    assert "no renderer of model 'toy_integrator' matches env 'side_track-v0'" in results["side_track_toy_integrator-check_pairing"].message
    declared = check_registry(registry, ["side_track"], xfail={"check_env_has_renderer": "no side renderer yet"}, select="renderer")
    assert [(r.id, r.status) for r in declared] == [("side_track-check_env_has_renderer", "XFAIL")]


# --------------------------------------------------------------------------------------------- the check table


def test_every_check_takes_one_subject_and_is_registered_under_its_kind() -> None:
    import importlib
    import inspect

    from lvspc_core.testing import checks_env, registry

    for kind in ("model", "renderer", "env", "cost"):
        for check in checks_for(kind):
            assert list(inspect.signature(check).parameters) == ["subject"], check.__name__
            assert check.__module__ == f"lvspc_core.testing.checks_{kind}"
        assert set(checks_for(kind, quick=True)) < set(checks_for(kind))
    before = checks_for("env")
    importlib.reload(checks_env)  # registering again replaces, it does not repeat
    assert [c.__name__ for c in checks_for("env")] == [c.__name__ for c in before]
    with pytest.raises(ValueError, match="unknown component kind 'sensor'"):
        registry.check("sensor")


def test_a_subject_says_which_companion_a_check_lacks() -> None:
    renderer = Subject(toy_renderer_spec())
    with pytest.raises(AssertionError, match="renderer 'toy_dot' needs its model 'toy_integrator'"):
        renderer.paired_model()
    other = dataclasses.replace(MODEL, name="other_model")
    with pytest.raises(AssertionError, match="is for model 'toy_integrator', but model 'other_model' was given"):
        Subject(toy_renderer_spec(), model=other).paired_model()
    with pytest.raises(AssertionError, match="cost 'toy_track/toy_integrator' needs a task, or its env 'toy_track'"):
        Subject(toy_cost_spec(), model=MODEL).paired_task()
    assert Subject(toy_cost_spec(), model=MODEL, env=toy_env_spec()).paired_task() == ToyTrackEnv().test_tasks()[0]


# --------------------------------------------------------------------------------------------- quick checks before a run


def test_quick_checks_pass_on_a_sound_pairing(toy_registry) -> None:
    from lvspc_core.testing import run_quick_checks

    results = run_quick_checks(toy_registry.pairing("toy_integrator", "toy_track"))
    expected = [c.__name__ for kind in ("model", "renderer", "env", "cost") for c in checks_for(kind, quick=True)]
    assert [r.check for r in results] == expected and all(r.status == "PASS" for r in results)


def test_quick_checks_stop_at_the_first_failure_with_its_message(toy_registry) -> None:
    from lvspc_core.contracts.specs import Pairing
    from lvspc_core.testing import run_quick_checks

    sound = toy_registry.pairing("toy_integrator", "toy_track")
    builds: list[str] = []

    class Counted(_Float64Observations):
        def __init__(self) -> None:
            builds.append("env")
            super().__init__()

    broken_env = Pairing(sound.model, sound.renderer, _env(Counted), sound.cost)
    with pytest.raises(ContractError) as err:
        run_quick_checks(broken_env)
    [line] = str(err.value).splitlines()
    assert line.startswith("FAIL  toy_track-check_env_observation_spec: reset: observation dtype float64")
    assert line.endswith(" (`lvspc check toy_integrator toy_track-v0` runs every contract check)")
    assert builds == ["env", "env"]  # check_env_api passed, check_env_observation_spec failed, nothing after it
    builds.clear()
    broken_model = Pairing(_model(dynamics=_nan_for_negative_x), sound.renderer, _env(Counted), sound.cost)
    with pytest.raises(ContractError, match="FAIL  toy_integrator-check_dynamics_finite: dynamics are not finite"):
        run_quick_checks(broken_model)
    assert builds == []  # the env was never built
