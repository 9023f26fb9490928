"""Algorithms 1 and 2 of the paper, in its words: act on an image, run an episode, learn after it, repeat.

``act(o_t)``: the ensemble turns the image into (μʸ, Σʸ); a sample y_t ~ N(μʸ, Σʸ) updates the GP-UKF belief
over z; MPPI plans over the transition distribution p_z = N(f̂_ρ(z, u) [+ μ_f], Q(z, u)) with the task cost and
its β·σᶻ term, and the first action is applied. ``episode()`` repeats that until the goal, a failure or the time
limit, and keeps (μʸ, Σʸ, u) for D. ``learn(D)`` identifies ρ on D's high-certainty windows and fits the GP
that says where the simple model is wrong — each only if the variant learns it (lvspc_core/variants.py).

Numerical trouble is local: a NaN/inf or a failed factorisation in perception, filtering or MPPI ends the
episode as a failure naming the stage and step (one guard, :func:`_stage`); one in system identification or the
GP fit skips that learning step (``sysid_failure`` / ``gp_failure``) and keeps the previous ρ or GP.

:class:`LvspcLearner` is LVSPC as Algorithm 1's learner (the controller, D, the β schedule and seeds): it meets
the :class:`~lvspc_core.contracts.protocol.Learner` contract that the outer loop over K episodes
(lvspc_core/harness/loop.py ``train``) runs, as an RL baseline's learner does, and hands each episode over as an
:class:`~lvspc_core.contracts.protocol.EpisodeRecord`. The controller takes its configuration sections as
:class:`Settings`; building a run (perception, plugins, resume checks) is lvspc_core/harness/runner.py's.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
import torch

from lvspc_core.config import FilterConfig, GPConfig, MPPIConfig, SysIdConfig
from lvspc_core.contracts.protocol import EpisodeRecord, beta_for_episode, episode_seed, evaluation_seed, outcome
from lvspc_core.contracts.specs import ComplexEnv, Pairing
from lvspc_core.control.cost import PlanningCost, build_cost
from lvspc_core.control.mppi import MPPI
from lvspc_core.filtering.gpukf import GPUKF, Belief
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.learning.sysid import identify
from lvspc_core.perception.ensemble import Ensemble
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory
from lvspc_core.variants import Variant


def _numerical_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean "the numbers went bad" (not a bug): they fail an episode, never the run."""
    errors: list[type[BaseException]] = [ArithmeticError, torch.linalg.LinAlgError]
    try:
        from linear_operator.utils.errors import NanError, NotPSDError

        errors += [NanError, NotPSDError]
    except ImportError:  # pragma: no cover - gpytorch always brings linear_operator
        pass
    return tuple(errors)


NUMERICAL_ERRORS = _numerical_errors()


def finite(value: Any) -> bool:
    """True if every number in a (nested) tensor / array / float / mapping / sequence value is finite."""
    if isinstance(value, torch.Tensor):
        return bool(torch.isfinite(value).all()) if value.is_floating_point() or value.is_complex() else True
    if isinstance(value, np.ndarray):
        return bool(np.isfinite(value).all()) if np.issubdtype(value.dtype, np.inexact) else True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, Mapping):
        return all(finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(finite(v) for v in value)
    return True


def describe_error(exc: BaseException) -> str:
    name = type(exc).__name__.lstrip("_")  # torch raises a private _LinAlgError subclass
    text = str(exc).strip().splitlines()
    return f"{name}: {text[0][:200]}" if text else name


class EpisodeFailure(Exception):
    """A stage of the online loop produced non-finite numbers: the episode ends as a failure with this reason."""


@contextlib.contextmanager
def _stage(stage: str, step: int) -> Iterator[None]:
    try:
        yield
    except NUMERICAL_ERRORS as exc:
        raise EpisodeFailure(f"numerical error ({stage}) at step {step}: {describe_error(exc)}") from exc


def _require_finite(what: str, step: int, *values: Any) -> None:
    if not all(finite(v) for v in values):
        raise EpisodeFailure(f"non-finite {what} at step {step}")


@dataclass(frozen=True)
class Settings:
    """The sections of the run configuration the online loop and the learning read, with the task cost's
    β_max and MPPI temperature filled in where the configuration leaves them unset
    (:func:`lvspc_core.harness.runner.controller_settings` makes them from a run's configuration)."""

    variant: Variant
    filter: FilterConfig
    mppi: MPPIConfig
    sysid: SysIdConfig
    gp: GPConfig
    beta_max: float
    seed: int
    compile_dynamics: bool


#: What an episode adds to D: a :class:`Trajectory`, or one per simple model (lvspc_core/switching.py).
DataT = TypeVar("DataT")


@dataclass
class EpisodeResult(Generic[DataT]):
    """What one episode produced: the data for D and the numbers for the metrics (``details``: the agent's own,
    such as the steps each simple model decided)."""

    trajectory: DataT
    success: bool
    steps: int
    env_cost: float
    events: dict[str, int]
    failure_reason: str | None
    wall_time_s: float
    step_time_s: float
    frames: list[dict[str, Any]] = field(default_factory=list)
    task: dict[str, Any] | None = None
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Episode:
    """The online loop's state within one episode."""

    cost: PlanningCost
    beta: float
    ukf: GPUKF
    mppi: MPPI
    belief: Belief | None = None
    u_prev: torch.Tensor | None = None
    step: int = 0
    kept: list[Action] = field(default_factory=list)


@dataclass(frozen=True)
class Action:
    """One decision of Algorithm 2: the control, and what D and the recorded frames keep of it."""

    u: torch.Tensor
    mu_y: torch.Tensor
    var_y: torch.Tensor
    belief: Belief


class Controller:
    """LVSPC's online loop and learning for one (model, env) pairing."""

    def __init__(self, pairing: Pairing, ensemble: Ensemble, settings: Settings, device: torch.device, dtype: torch.dtype):
        self.pairing, self.model, self.ensemble, self.settings = pairing, pairing.model, ensemble, settings
        self.variant = settings.variant
        self.device, self.dtype = device, dtype
        self.dyn = SymbolicDynamics.from_model(self.model)
        self.rho = self.model.nominal_parameters.copy()
        self.gp: TransitionGP | None = None
        self.generator = torch.Generator(device="cpu").manual_seed(settings.seed)
        self._episode: _Episode | None = None

    @property
    def beta_max(self) -> float:
        return self.settings.beta_max

    def dynamics(self) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """The simple model's f̂_ρ at the current ρ, batched in torch."""
        rho = torch.as_tensor(self.rho, dtype=self.dtype, device=self.device)
        dyn = self.dyn.fused if self.settings.compile_dynamics else self.dyn
        return lambda z, u: dyn(z, u, rho)

    # Algorithm 2 --------------------------------------------------------------------------------------
    def begin(self, task: Mapping[str, Any], beta: float) -> None:
        """Start an episode on ``task``: its cost, a fresh filter, and MPPI over the current p_z."""
        cost = build_cost(self.pairing.cost, task, self.device, self.dtype)
        dynamics = self.dynamics()
        in_filter = self.gp if self.variant.gp_in_filter else None
        in_control = self.gp if self.variant.gp_in_control else None
        ukf = GPUKF(dynamics, self.model.observation_dim, self.settings.filter, transition=in_filter, state_dim=self.model.state_dim)
        mppi = MPPI(
            dynamics,
            self.model.control_lower,
            self.model.control_upper,
            self.settings.mppi,
            generator=self.generator,
            device=self.device,
            dtype=self.dtype,
            transition=in_control,
        )
        mppi.reset()
        self._episode = _Episode(cost, beta, ukf, mppi)

    def _current(self) -> _Episode:
        assert self._episode is not None, "begin() an episode before acting in it"
        return self._episode

    def perceive(self, observation: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """A step's first stage: the ensemble's (μʸ, σʸ²) on the image."""
        e = self._current()
        e.step += 1
        with _stage("perception", e.step):
            with torch.inference_mode():
                mu, var = self.ensemble.predict(torch.as_tensor(observation, dtype=torch.float32, device=self.device)[None])
            mu, var = mu[0].to(self.dtype), var[0].to(self.dtype)
            _require_finite("ensemble output (perception)", e.step, mu, var)
        return mu, var

    def track(self, mu: torch.Tensor, var: torch.Tensor) -> Belief:
        """y ~ N(μʸ, Σʸ) updates the GP-UKF belief over z, with the action applied since the last image."""
        e = self._current()
        with _stage("filtering", e.step):
            y = mu
            if self.settings.filter.sample_observation:
                y = mu + var.sqrt() * torch.randn(mu.shape, generator=self.generator, dtype=self.dtype).to(self.device)
            if e.belief is None:
                e.belief = e.ukf.initial_belief(y, var, self.model.unobserved_initial_std)
            else:
                e.belief = e.ukf.step(e.belief, e.u_prev, y, var)
            _require_finite("belief (filtering, GP-UKF)", e.step, e.belief.mean, e.belief.cov)
        return e.belief

    def plan(self) -> torch.Tensor:
        """MPPI over p_z from the belief's mean, with the task cost and its β·σᶻ term: the action to apply."""
        e = self._current()
        assert e.belief is not None, "track() the step's image before planning"
        with _stage("control", e.step):
            # Only u: MPPI gives non-finite sample costs zero weight, and reading its cost would force a second rollout.
            u = e.mppi.command(e.belief.mean, e.cost, e.beta)
            _require_finite("control (control, MPPI)", e.step, u)
        return u

    def take_over(self, previous: Controller) -> None:
        """Plan on from ``previous``'s plan (a controller of another simple model with the same controls) when
        it hands this one the decisions mid-episode (lvspc_core/switching.py)."""
        self._current().mppi.continue_from(previous._current().mppi)

    def applied(self, action: Action) -> None:
        """The action the system received: the next filter step's u, and one row of D."""
        e = self._current()
        e.u_prev = action.u
        e.kept.append(action)

    def act(self, observation: np.ndarray) -> Action:
        """Image → ensemble (μʸ, Σʸ) → y ~ N(μʸ, Σʸ) → GP-UKF belief over z → MPPI → u."""
        mu, var = self.perceive(observation)
        belief = self.track(mu, var)
        action = Action(self.plan(), mu, var, belief)
        self.applied(action)
        return action

    def finish(self) -> tuple[Trajectory, int, dict[str, Any]]:
        """End the episode: its data for D, its steps, and nothing else to report."""
        e, self._episode = self._current(), None
        return self._trajectory(e.kept), e.step, {}

    def episode(self, env: ComplexEnv, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False) -> EpisodeResult[Trajectory]:
        """Algorithm 2 on ``env`` (:func:`play`)."""
        return play(self, env, task, seed, beta, max_steps, record)

    def _trajectory(self, kept: list[Action]) -> Trajectory:
        """(μʸ_t, Σʸ_t, u_t) of every step that chose an action: what Algorithm 2 adds to D."""
        as_rows = lambda values, width: np.asarray([v.detach().cpu().numpy() for v in values], dtype=np.float64).reshape(-1, width)  # noqa: E731
        m, k = self.model.observation_dim, self.model.control_dim
        return Trajectory(as_rows([a.mu_y for a in kept], m), as_rows([a.var_y for a in kept], m), as_rows([a.u for a in kept], k))

    def frame(self, observation: np.ndarray, action: Action) -> dict[str, Any]:
        """What a recorded episode's video shows of one step (lvspc_core/harness/results.py ``save_episode``)."""
        mppi = self._episode.mppi if self._episode is not None else None
        return {
            "image": observation.copy(),
            "mu_y": action.mu_y.detach().cpu().numpy(),
            "sigma_y": action.var_y.sqrt().detach().cpu().numpy(),
            "belief": action.belief.mean.detach().cpu().numpy(),
            "plan": mppi.last_rollout.detach().cpu().numpy() if mppi is not None else None,
            "plan_sigma": mppi.last_sigma.detach().cpu().numpy() if mppi is not None else None,
        }

    # Algorithm 1's learning step ---------------------------------------------------------------------
    def learn(self, data: list[Trajectory], progress: bool = False) -> dict[str, Any]:
        """After an episode: system identification of ρ, then the GP fit — each only if the variant learns it.

        Returns the metrics of both steps, and their durations as ``sysid_time_s`` / ``gp_time_s``.
        """
        stats: dict[str, Any] = {}
        tick = time.perf_counter()
        usable = [t for t in data if len(t) > self.settings.sysid.window]
        if self.variant.identify_parameters and self.model.parameter_dim > 0 and usable:
            stats.update(self._identify(usable, progress))
        stats["sysid_time_s"] = time.perf_counter() - tick
        tick = time.perf_counter()
        if self.variant.learns_gp and any(len(t) > 1 for t in data):
            stats.update(self._fit_gp([t for t in data if len(t) > 1], progress))
        stats["gp_time_s"] = time.perf_counter() - tick
        return stats

    def _identify(self, usable: list[Trajectory], progress: bool) -> dict[str, Any]:
        try:
            result = identify(self.model, usable, self.settings.sysid, self.rho, progress=progress)
            rho = np.asarray(result.rho, dtype=np.float64)
            if not finite(rho):
                raise FloatingPointError(f"system identification returned ρ = {rho.tolist()}")
        except NUMERICAL_ERRORS as exc:
            return {"sysid_failure": f"{describe_error(exc)}; kept ρ = {self.rho.tolist()}"}
        self.rho = rho
        fields = ("windows_used", "windows_dropped", "nll_before", "nll_after", "p_value", "reason")
        return {"sysid": {**{f: getattr(result, f) for f in fields}, "fitted_rho": result.fitted_rho.tolist()}}

    def _new_gp(self) -> TransitionGP:
        return TransitionGP.create(
            self.model.state_dim, self.model.control_dim, self.settings.gp, free_mean=self.variant.free_mean, device=self.device, dtype=self.dtype
        )

    def _fit_gp(self, data: list[Trajectory], progress: bool) -> dict[str, Any]:
        previous = copy.deepcopy(self.gp.state_dict()) if self.gp is not None else None
        try:
            if self.gp is None:
                self.gp = self._new_gp()
            fit = self.gp.fit(data, self.dynamics(), self.settings.filter, self.model.unobserved_initial_std, generator=self.generator, progress=progress)
            # Parameters only: buffers such as a constraint's upper bound are legitimately inf.
            if not (finite(fit.get("loss_final")) and all(finite(q) for q in self.gp.parameters())):
                raise FloatingPointError("the GP fit produced a non-finite loss or parameters")
        except NUMERICAL_ERRORS as exc:
            if previous is None:
                self.gp = None
            else:
                self.gp.load_state_dict(previous)
            return {"gp_failure": f"{describe_error(exc)}; kept {'the previous GP' if previous is not None else 'no GP'}"}
        # Durations are not reproducible: they go to timings.jsonl, not to the metrics.
        return {"gp": {k: v for k, v in fit.items() if isinstance(v, (int, float, str)) and not k.endswith("time_s")}}

    # the learned state, for checkpoints ----------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"rho": self.rho.copy(), "gp": self.gp.state_dict() if self.gp is not None else None, "generator": self.generator.get_state()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a checkpoint, refusing (ValueError) one a run could never have written: ρ of another shape,
        not finite or outside the model's parameter bounds, or a GP that does not load or is not finite."""
        rho = np.asarray(state["rho"], dtype=np.float64)
        lo, hi = self.model.parameter_bounds
        if rho.shape != lo.shape:
            raise ValueError(f"ρ has shape {rho.shape}, model {self.model.name!r} has {lo.shape}")
        slack = 1e-9 * np.maximum(1.0, np.abs(hi - lo))
        if not (np.isfinite(rho).all() and (rho >= lo - slack).all() and (rho <= hi + slack).all()):
            raise ValueError(f"ρ = {rho.tolist()} is not finite or outside the bounds {lo.tolist()}..{hi.tolist()}")
        gp = None
        if state["gp"] is not None:
            gp = self._new_gp()
            try:
                gp.load_state_dict(state["gp"])
            except (RuntimeError, KeyError, TypeError) as exc:
                raise ValueError(f"the GP's state does not load ({' '.join(str(exc).split())[:80]})") from None
            if not all(finite(q) for q in gp.parameters()):
                raise ValueError("the GP's parameters are not finite")
        self.generator.set_state(state["generator"])
        self.rho, self.gp = rho, gp


class Agent(Protocol[DataT]):
    """What :func:`play` needs: LVSPC's :class:`Controller`, or a
    :class:`~lvspc_core.switching.SwitchingController` over several of them."""

    def begin(self, task: Mapping[str, Any], beta: float) -> None: ...

    def act(self, observation: np.ndarray) -> Action: ...

    def frame(self, observation: np.ndarray, action: Action) -> dict[str, Any]: ...

    def finish(self) -> tuple[DataT, int, dict[str, Any]]: ...


def play(
    agent: Agent[DataT], env: ComplexEnv, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False
) -> EpisodeResult[DataT]:
    """Algorithm 2: act until the goal, a failure, or the time limit; return the episode's data.

    Success is the first step whose ``info["goal_reached"]`` is true; ``failed``, the env's own
    ``terminated``/``truncated`` or ``max_steps`` end it as a failure (:func:`outcome`).
    """
    started = time.perf_counter()
    observation, info = env.reset(seed=seed, options={"task": dict(task)} if task is not None else None)
    episode_task = dict(info["task"]) if isinstance(info.get("task"), Mapping) else None
    agent.begin(info["task"], beta)
    frames: list[dict[str, Any]] = []
    events: dict[str, int] = {}
    env_cost, control_time, decisions = 0.0, 0.0, 0
    success, failure = False, "time limit"
    for _ in range(max_steps):
        tick = time.perf_counter()
        try:
            action = agent.act(observation)
        except EpisodeFailure as exc:
            failure = str(exc)
            break
        finally:
            control_time += time.perf_counter() - tick
        decisions += 1
        if record:
            frames.append(agent.frame(observation, action))
        observation, _, terminated, truncated, info = env.step(action.u.detach().cpu().numpy().astype(np.float64))
        env_cost += float(info["env_cost"])
        for name, happened in info["events"].items():
            events[name] = events.get(name, 0) + int(bool(happened))
        ended = outcome(info, terminated, truncated)
        if ended is not None:
            success, failure = ended
            break
    data, steps, details = agent.finish()
    return EpisodeResult(
        data,
        success,
        steps,
        env_cost,
        events,
        None if success else failure,
        time.perf_counter() - started,
        control_time / max(1, decisions),
        frames,
        episode_task,
        details,
    )


class EpisodeRunner(Protocol):
    """What :func:`evaluate` and :class:`LvspcLearner` run episodes with (:meth:`Controller.episode`)."""

    def episode(self, env: ComplexEnv, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False) -> EpisodeResult[Any]: ...


def evaluate(controller: EpisodeRunner, env: ComplexEnv, tasks: list[dict[str, Any]], beta: float, max_steps: int) -> dict[str, Any]:
    """Success rate of the current controller on the fixed test tasks (nothing is learned from them), each
    task's outcome with its env events (steps on which each happened, e.g. the rope's snags), and the mean
    return: the env's own, −Σ ``info["env_cost"]`` (a baseline's under reward mode ``env-v1``; a DeepMind
    Control task's return, its only score)."""
    outcomes = []
    for i, task in enumerate(tasks):
        r = controller.episode(env, task, evaluation_seed(i), beta, max_steps)
        outcomes.append(
            {"task": i, "success": r.success, "steps": r.steps, "return": -r.env_cost, "failure_reason": r.failure_reason, "events": r.events, **r.details}
        )
    return {
        "success_rate": sum(o["success"] for o in outcomes) / max(1, len(outcomes)),
        "mean_return": float(np.mean([o["return"] for o in outcomes])) if outcomes else math.nan,
        "tasks": outcomes,
    }


# Algorithm 1's learner ----------------------------------------------------------------------------


class LvspcLearner:
    """LVSPC as Algorithm 1's learner: the controller, the data D, and the run's β schedule and seeds.

    ``names`` (model, env, variant, seed) label a recorded episode's video.
    """

    state_keys = ("controller", "data")

    def __init__(
        self,
        controller: Controller,
        env: ComplexEnv,
        tasks: list[dict[str, Any]],
        seed: int,
        beta_ramp_episodes: int,
        max_steps: int,
        record_episodes: Sequence[int],
        names: Mapping[str, Any],
    ) -> None:
        self.controller, self.env, self.tasks, self.seed = controller, env, tasks, seed
        self.beta_ramp_episodes, self.max_steps, self.record_episodes = beta_ramp_episodes, max_steps, record_episodes
        self.names = dict(names)
        self.data: list[Trajectory] = []

    def beta(self, episode: int) -> float:
        return beta_for_episode(episode, self.controller.beta_max, self.beta_ramp_episodes)

    def episode(self, episode: int) -> EpisodeResult:
        record = episode in self.record_episodes
        return self.controller.episode(self.env, None, episode_seed(self.seed, episode), self.beta(episode), self.max_steps, record=record)

    def learn(self, episode: int, result: EpisodeResult[Trajectory]) -> EpisodeRecord:
        """D += the episode; ρ and the GP from D (:meth:`Controller.learn`)."""
        if len(result.trajectory) > 0:
            self.data.append(result.trajectory)
        stats = self.controller.learn(self.data)
        sysid_s, gp_s = stats.pop("sysid_time_s"), stats.pop("gp_time_s")
        rho = self.controller.rho
        return self.record(episode, result, {"rho": rho.tolist(), **stats}, sysid_s, gp_s, f"ρ={np.array2string(rho, precision=3)}")

    def record(self, episode: int, result: EpisodeResult[Any], learned: Mapping[str, Any], sysid_s: float, gp_s: float, state: str) -> EpisodeRecord:
        """What the recorder keeps of an episode and the learning after it (``learned``; ``state``: its summary
        in the progress line)."""
        beta = self.beta(episode)
        metrics = {
            "success": result.success,
            "steps": result.steps,
            "env_cost": result.env_cost,
            "events": result.events,
            "failure_reason": result.failure_reason,
            "beta": beta,
            **learned,
        }
        message = (
            f"episode {episode:3d}: {'success' if result.success else 'fail   '} in {result.steps:3d} steps"
            f" ({result.failure_reason or 'goal'}), β={beta:.2f}, {state}, {1000 * result.step_time_s:.0f} ms/step"
        )
        return EpisodeRecord(
            metrics,
            {"rollout_s": result.wall_time_s, "control_step_s": result.step_time_s, "sysid_s": sysid_s, "gp_s": gp_s},
            {"rollout_s": result.wall_time_s, "sysid_s": sysid_s, "gp_s": gp_s},
            message,
            (result.frames, self._video_meta(result, episode, beta)) if episode in self.record_episodes else None,
        )

    def evaluate(self, after: int) -> dict[str, Any]:
        """With the β of the next training episode."""
        return evaluate(self.controller, self.env, self.tasks, self.beta(after + 1), self.max_steps)

    def state(self) -> dict[str, Any]:
        # D's arrays are stored as tensors (Trajectory.from_dict reads both)
        return {"controller": self.controller.state_dict(), "data": [asdict(t) for t in self.data]}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.controller.load_state_dict(state["controller"])
        self.data = [Trajectory.from_dict(t) for t in state["data"]]

    def _video_meta(self, result: EpisodeResult, episode: int, beta: float) -> dict[str, Any]:
        """What a video needs besides the frames: names, the task, the outcome."""
        model = self.controller.model
        return {
            **self.names,
            "episode": episode,
            "beta": beta,
            "state_names": list(model.state_names),
            "observation_dim": model.observation_dim,
            "control_names": list(model.control_names),
            "dt": model.dt,
            "task": result.task,
            "success": result.success,
            "steps": result.steps,
            "failure_reason": result.failure_reason,
        }


#: The keys of an LVSPC run's saved state (the recorder's and the learner's).
STATE_KEYS = frozenset({"episode", "rng", "metrics", *LvspcLearner.state_keys})
