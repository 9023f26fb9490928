"""Contract checks for an :class:`~lvspc_core.contracts.specs.EnvSpec` (and the env its factory builds).

After Gymnasium's ``check_env``: the reset/step API and its types, observations of the declared image spec
(the spec a paired renderer must share), seeded determinism of reset and step (outputs copied before they
are compared, since envs may reuse buffers), clipping of out-of-bounds actions, the ``info`` keys the runner
and the metrics read, fixed test tasks, and ``close()`` twice.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from lvspc_core.contracts.specs import REQUIRED_INFO_KEYS, ComplexEnv, EnvSpec
from lvspc_core.testing.registry import check
from lvspc_core.testing.subject import Subject

SEED = 0
STEPS = 5


@contextmanager
def _env(spec: EnvSpec) -> Iterator[ComplexEnv]:
    env = spec.factory()
    try:
        yield env
    finally:
        env.close()


def _actions(spec: EnvSpec, env: ComplexEnv, count: int = STEPS, seed: int = SEED) -> np.ndarray:
    lo, hi = np.asarray(env.action_low, dtype=np.float64), np.asarray(env.action_high, dtype=np.float64)
    return np.random.default_rng(seed).uniform(lo, hi, size=(count, spec.control_dim))


def _episode(env: ComplexEnv, actions: np.ndarray, seed: int = SEED) -> list[tuple[np.ndarray, dict[str, Any]]]:
    """(observation, info) after reset and after each action, copied as they come."""
    obs, info = env.reset(seed=seed, options={"task": env.test_tasks()[0]})
    out = [(np.array(obs, copy=True), copy.deepcopy(info))]
    for action in actions:
        obs, _, terminated, truncated, info = env.step(action)
        out.append((np.array(obs, copy=True), copy.deepcopy(info)))
        if terminated or truncated:
            break
    return out


def _same(a: list[tuple[np.ndarray, dict[str, Any]]], b: list[tuple[np.ndarray, dict[str, Any]]]) -> str | None:
    """Why two recorded episodes differ, or None."""
    if len(a) != len(b):
        return f"one episode lasted {len(a) - 1} steps, the other {len(b) - 1}"
    for t, ((oa, ia), (ob, ib)) in enumerate(zip(a, b)):
        what = "reset" if t == 0 else f"step {t}"
        if not np.array_equal(oa, ob):
            return f"observations differ after {what}"
        if not np.array_equal(np.asarray(ia["true_state"]), np.asarray(ib["true_state"])):
            return f"info['true_state'] differs after {what}"
    return None


@check("env", quick=True)
def check_env_api(subject: Subject[EnvSpec]) -> None:
    """Gymnasium-style reset/step signatures and types; reward = −info['env_cost']; attributes match the spec."""
    spec = subject.spec
    with _env(spec) as env:
        assert env.image_spec == spec.image_spec, f"env.image_spec {env.image_spec} differs from the registered {spec.image_spec}"
        for name in ("action_low", "action_high"):
            shape = np.shape(getattr(env, name))
            assert shape == (spec.control_dim,), f"env.{name} has shape {shape}, expected ({spec.control_dim},)"
        assert np.all(np.asarray(env.action_low) < np.asarray(env.action_high)), "action_low must be below action_high"
        assert env.max_steps == spec.max_steps, f"env.max_steps {env.max_steps} differs from the registered {spec.max_steps}"
        result = env.reset(seed=SEED)
        assert isinstance(result, tuple) and len(result) == 2, "reset(seed=...) must return (observation, info)"
        assert isinstance(result[1], dict), f"reset's info is a {type(result[1]).__name__}, expected dict"
        for t, action in enumerate(_actions(spec, env)):
            result = env.step(action)
            assert isinstance(result, tuple) and len(result) == 5, (
                "step(action) must return (observation, reward, terminated, truncated, info)"
            )
            _, reward, terminated, truncated, info = result
            assert isinstance(reward, (float, np.floating)), f"reward is a {type(reward).__name__}, expected float"
            assert isinstance(terminated, (bool, np.bool_)), f"terminated is a {type(terminated).__name__}, expected bool"
            assert isinstance(truncated, (bool, np.bool_)), f"truncated is a {type(truncated).__name__}, expected bool"
            assert isinstance(info, dict), f"step's info is a {type(info).__name__}, expected dict"
            cost = info.get("env_cost")
            assert cost is not None and math.isclose(float(reward), -float(cost), rel_tol=1e-9, abs_tol=1e-12), (
                f"step {t + 1}: reward {reward} is not -info['env_cost'] ({cost})"
            )
            if terminated or truncated:
                break


@check("env", quick=True)
def check_env_observation_spec(subject: Subject[EnvSpec]) -> None:
    """Observations are float32 [C, H, W] of the env's image spec (the spec its renderer must share), in range."""
    spec = subject.spec
    expected = spec.image_spec.shape
    lo, hi = spec.image_spec.low, spec.image_spec.high
    with _env(spec) as env:
        for t, (obs, _) in enumerate(_episode(env, _actions(spec, env))):
            what = "reset" if t == 0 else f"step {t}"
            assert isinstance(obs, np.ndarray), f"{what}: observation is a {type(obs).__name__}, expected numpy array"
            assert obs.shape == expected, f"{what}: observation shape {obs.shape}, expected {expected} [C, H, W]"
            assert obs.dtype == np.float32, f"{what}: observation dtype {obs.dtype}, expected float32"
            assert np.all(np.isfinite(obs)), f"{what}: observation has non-finite pixels"
            assert obs.min() >= lo and obs.max() <= hi, (
                f"{what}: pixel values span [{obs.min():.4g}, {obs.max():.4g}], outside [{lo}, {hi}]"
            )


@check("env")
def check_env_seeded_determinism(subject: Subject[EnvSpec]) -> None:
    """The same seed, task and actions give the same observations and true states, in one env and in two."""
    spec = subject.spec
    with _env(spec) as env:
        actions = _actions(spec, env)
        first = _episode(env, actions)
        second = _episode(env, actions)
    why = _same(first, second)
    assert why is None, f"two episodes with the same seed and actions in one env differ: {why}"
    with _env(spec) as other:
        third = _episode(other, actions)
    why = _same(first, third)
    assert why is None, f"the same seed and actions in a second env from the factory differ: {why}"


@check("env")
def check_env_action_clipping(subject: Subject[EnvSpec]) -> str | None:
    """An action beyond the bounds acts as the bound itself (clipped), or is rejected with ValueError."""
    spec = subject.spec
    with _env(spec) as env:
        lo, hi = np.asarray(env.action_low, dtype=np.float64), np.asarray(env.action_high, dtype=np.float64)
        span = hi - lo
        for bound, beyond in ((hi, hi + 10 * span), (lo, lo - 10 * span)):
            clipped = _episode(env, np.repeat(bound[None], 2, axis=0))
            if _same(clipped, _episode(env, np.repeat(bound[None], 2, axis=0))) is not None:
                return "inconclusive: the env is not deterministic under a seed (see check_env_seeded_determinism)"
            try:
                wild = _episode(env, np.repeat(beyond[None], 2, axis=0))
            except ValueError:
                continue
            why = _same(clipped, wild)
            assert why is None, (
                f"action {beyond.tolist()} (outside [{lo.tolist()}, {hi.tolist()}]) was neither clipped to "
                f"{bound.tolist()} nor rejected: {why}"
            )
    return None


@check("env", quick=True)
def check_env_info_keys(subject: Subject[EnvSpec]) -> None:
    """reset and step infos carry every key in REQUIRED_INFO_KEYS, with the documented types."""
    spec = subject.spec
    with _env(spec) as env:
        for t, (_, info) in enumerate(_episode(env, _actions(spec, env))):
            what = "reset" if t == 0 else f"step {t}"
            missing = [key for key in REQUIRED_INFO_KEYS if key not in info]
            assert not missing, f"{what}: info lacks {missing}"
            for key in ("goal_reached", "failed"):
                assert isinstance(info[key], (bool, np.bool_)), f"{what}: info[{key!r}] is {type(info[key]).__name__}, expected bool"
            reason = info["failure_reason"]
            assert reason is None or isinstance(reason, str), f"{what}: info['failure_reason'] must be str or None"
            events = info["events"]
            assert isinstance(events, dict) and all(isinstance(v, (bool, np.bool_)) for v in events.values()), (
                f"{what}: info['events'] must be a dict of bools, got {events!r}"
            )
            state = np.asarray(info["true_state"])
            assert state.dtype.kind == "f" and np.all(np.isfinite(state)), f"{what}: info['true_state'] must be finite floats"
            assert math.isfinite(float(info["env_cost"])), f"{what}: info['env_cost'] must be a finite number"
            assert isinstance(info["task"], dict), f"{what}: info['task'] must be a dict"
            try:
                json.dumps(info["task"])
            except TypeError as exc:
                raise AssertionError(f"{what}: info['task'] is not JSON-able: {exc}") from None


@check("env")
def check_env_test_tasks(subject: Subject[EnvSpec]) -> None:
    """test_tasks() is a non-empty, JSON-able list, the same on every call and in every env instance."""
    spec = subject.spec
    with _env(spec) as env:
        tasks = env.test_tasks()
        again = env.test_tasks()
    with _env(spec) as other:
        third = other.test_tasks()
    assert isinstance(tasks, list) and tasks, "test_tasks() must return a non-empty list"
    try:
        text = json.dumps(tasks, sort_keys=True)
    except TypeError as exc:
        raise AssertionError(f"test_tasks() is not JSON-able: {exc}") from None
    assert text == json.dumps(again, sort_keys=True), "test_tasks() changed between two calls"
    assert text == json.dumps(third, sort_keys=True), "test_tasks() differs between two env instances"


@check("env")
def check_env_close_twice(subject: Subject[EnvSpec]) -> None:
    """close() may be called twice (the runner closes on every exit path)."""
    spec = subject.spec
    env = spec.factory()
    env.reset(seed=SEED)
    env.close()
    env.close()
