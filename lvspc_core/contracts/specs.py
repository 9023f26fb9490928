"""The typed values plugins hand to the framework.

Registration hooks (see :mod:`lvspc_core.contracts.hookspecs`) return these objects. Each one validates itself in
``__post_init__`` so that a malformed registration fails *at registration*, with a message that says which
field is wrong, instead of as a ``KeyError`` deep inside a run. The plugin manager adds the plugin's name to
that message (:class:`lvspc_core.contracts.registry.PluginLoadError`).

Conventions shared by every component:

* simple-model states are ``z[..., n]``, controls ``u[..., k]``, parameters ``rho[..., p]``;
  the latent observation is ``y = C z = z[..., :m]`` (the paper's ``C = [I_m 0]``);
* images are ``float32`` arrays ``[..., C, H, W]`` with values in ``[0, 1]`` (channels first, as torch wants);
* world coordinates of a simple model and of the complex environment it approximates are the same frame, so
  a goal expressed by the environment can be used directly by the task cost on ``z``;
* a ``factory`` is a callable or a ``"package.module:attribute"`` string naming one, imported when it is
  first called (:class:`LazyFactory`), so that registering an env does not import its simulator.
"""

from __future__ import annotations

import importlib
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    import casadi
    import torch

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class SpecError(ValueError):
    """A registered spec is malformed; the message names the field and what is allowed."""


def _require(condition: bool, spec: str, name: str, message: str) -> None:
    if not condition:
        raise SpecError(f"{spec} {name!r}: {message}")


def _check_name(spec: str, name: object) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise SpecError(
            f"{spec} name {name!r} is invalid: use lower-case letters, digits and '_', starting with a letter"
        )


def _check_callable(spec: str, name: str, fieldname: str, value: object) -> None:
    _require(callable(value), spec, name, f"field {fieldname!r} must be callable, got {type(value).__name__}")


_TARGET = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


class FactoryImportError(ImportError):
    """A factory named as ``"module:attr"`` could not be imported; the message names the plugin and the string."""


@dataclass(frozen=True)
class LazyFactory:
    """A factory named as ``"module:attr"`` (Gymnasium's entry-point strings), imported on its first call.

    Listing plugins then imports no simulator: the module that needs MuJoCo or PyBullet is imported when an env
    is first built. ``kwargs`` are passed on every call (Gymnasium's ``EnvSpec.kwargs``: one class, several
    registered settings). ``plugin`` says who registered it, for the import error; the plugin registry fills it in.
    """

    target: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    plugin: str = field(default="", compare=False)

    def resolve(self) -> Callable[..., Any]:
        """The object the string names; FactoryImportError naming the plugin, the string and the cause."""
        module_name, _, attribute = self.target.partition(":")
        who = f"plugin {self.plugin}: " if self.plugin else ""
        try:
            found: Any = importlib.import_module(module_name)
            for part in attribute.split("."):
                found = getattr(found, part)
        except (ImportError, AttributeError) as exc:
            raise FactoryImportError(
                f"{who}factory {self.target!r} could not be imported: {type(exc).__name__}: {exc}"
            ) from exc
        if not callable(found):
            raise FactoryImportError(f"{who}factory {self.target!r} names a {type(found).__name__}, not a callable")
        return found

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.resolve()(*args, **{**self.kwargs, **kwargs})


def _factory(spec: str, name: str, fieldname: str, value: object) -> Callable[..., Any]:
    """A factory field as given: a callable, or a ``"module:attr"`` string, which becomes a LazyFactory."""
    target = value.target if isinstance(value, LazyFactory) else value
    if isinstance(target, str):
        _require(
            bool(_TARGET.match(target)),
            spec,
            name,
            f"field {fieldname!r} = {target!r}: a factory given as a string must read 'package.module:attribute'",
        )
        return value if isinstance(value, LazyFactory) else LazyFactory(target)
    _check_callable(spec, name, fieldname, value)
    return value  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------- values


@dataclass(frozen=True)
class Parameter:
    """One physical parameter of a simple model (an entry of ρ), with the box system identification keeps."""

    name: str
    nominal: float
    lower: float
    upper: float
    description: str = ""

    def __post_init__(self) -> None:
        ok = all(math.isfinite(v) for v in (self.nominal, self.lower, self.upper))
        _require(ok, "Parameter", self.name, "nominal, lower and upper must be finite numbers")
        _require(
            self.lower <= self.nominal <= self.upper,
            "Parameter",
            self.name,
            f"needs lower <= nominal <= upper, got {self.lower} <= {self.nominal} <= {self.upper}",
        )


@dataclass(frozen=True)
class ImageSpec:
    """Shape and meaning of an image observation.

    ``streams`` splits the channels into modalities that the perception network processes with separate
    convolutional modules (the paper's rope CNN has an RGB and a depth module): ``(1,)`` is one grayscale
    stream, ``(3, 1)`` is RGB then depth. Values are ``float32`` in ``[low, high]``.
    """

    height: int
    width: int
    streams: tuple[int, ...] = (1,)
    stream_names: tuple[str, ...] = ("gray",)
    low: float = 0.0
    high: float = 1.0

    def __post_init__(self) -> None:
        _require(self.height > 0 and self.width > 0, "ImageSpec", f"{self.height}x{self.width}", "H, W > 0")
        _require(
            len(self.streams) > 0 and all(c > 0 for c in self.streams),
            "ImageSpec",
            str(self.streams),
            "streams must be a non-empty tuple of positive channel counts",
        )
        _require(
            len(self.stream_names) == len(self.streams),
            "ImageSpec",
            str(self.stream_names),
            "one name per stream",
        )
        _require(self.low < self.high, "ImageSpec", f"[{self.low}, {self.high}]", "low must be below high")

    @property
    def channels(self) -> int:
        return sum(self.streams)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, H, W) of one image."""
        return (self.channels, self.height, self.width)

    def to_dict(self) -> dict[str, Any]:
        return {
            "height": self.height,
            "width": self.width,
            "streams": list(self.streams),
            "stream_names": list(self.stream_names),
            "low": self.low,
            "high": self.high,
        }


# --------------------------------------------------------------------------------------------- simple model


DynamicsFn = Callable[["casadi.SX", "casadi.SX", "casadi.SX"], "casadi.SX"]


@dataclass(frozen=True)
class SimpleModel:
    """A simple model: its state, observation, controls, parameters and discrete dynamics.

    ``dynamics(z, u, rho)`` receives CasADi ``SX`` column vectors of sizes n, k, p and returns the next state
    ``z'`` (an ``SX`` of size n) one control period ``dt`` later, integrator included. It is written once;
    :mod:`lvspc_core.symbolic` derives the ``casadi.Function`` (for system identification) and the batched
    torch function (for the filter, MPPI and the GP) from it.

    ``sample_states(rng, count)`` draws states the model is meant to visit (contract checks and filter tests
    use them); ``sample_rollout_inputs(rng, count, steps)`` draws initial states ``[count, n]`` and random
    action sequences ``[count, steps, k]`` for offline data collection, covering what the paired task visits.
    """

    name: str
    state_names: tuple[str, ...]
    observation_dim: int
    control_names: tuple[str, ...]
    control_lower: tuple[float, ...]
    control_upper: tuple[float, ...]
    parameters: tuple[Parameter, ...]
    dt: float
    dynamics: DynamicsFn
    sample_states: Callable[[np.random.Generator, int], np.ndarray]
    sample_rollout_inputs: Callable[[np.random.Generator, int, int], tuple[np.ndarray, np.ndarray]]
    unobserved_initial_std: float = 1.0
    description: str = ""

    def __post_init__(self) -> None:
        _check_name("SimpleModel", self.name)
        n, k = len(self.state_names), len(self.control_names)
        _require(n > 0, "SimpleModel", self.name, "state_names must not be empty")
        _require(
            0 < self.observation_dim <= n,
            "SimpleModel",
            self.name,
            f"observation_dim must be in 1..{n} (y = z[:m]), got {self.observation_dim}",
        )
        _require(k > 0, "SimpleModel", self.name, "control_names must not be empty")
        _require(
            len(self.control_lower) == k and len(self.control_upper) == k,
            "SimpleModel",
            self.name,
            f"control_lower/control_upper need {k} entries (one per control)",
        )
        _require(
            all(lo < hi for lo, hi in zip(self.control_lower, self.control_upper)),
            "SimpleModel",
            self.name,
            "each control_lower must be below its control_upper",
        )
        _require(
            all(isinstance(p, Parameter) for p in self.parameters),
            "SimpleModel",
            self.name,
            "parameters must be a tuple of lvspc_core.contracts.specs.Parameter",
        )
        names = [p.name for p in self.parameters]
        _require(len(set(names)) == len(names), "SimpleModel", self.name, f"duplicate parameter names {names}")
        _require(self.dt > 0 and math.isfinite(self.dt), "SimpleModel", self.name, f"dt must be > 0, got {self.dt}")
        _require(self.unobserved_initial_std > 0, "SimpleModel", self.name, "unobserved_initial_std must be > 0")
        for fieldname in ("dynamics", "sample_states", "sample_rollout_inputs"):
            _check_callable("SimpleModel", self.name, fieldname, getattr(self, fieldname))

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def control_dim(self) -> int:
        return len(self.control_names)

    @property
    def parameter_dim(self) -> int:
        return len(self.parameters)

    @property
    def nominal_parameters(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters], dtype=np.float64)

    @property
    def parameter_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([p.lower for p in self.parameters], dtype=np.float64)
        hi = np.array([p.upper for p in self.parameters], dtype=np.float64)
        return lo, hi

    @property
    def observation_matrix(self) -> np.ndarray:
        """C = [I_m 0]: y = C z."""
        c = np.zeros((self.observation_dim, self.state_dim))
        c[:, : self.observation_dim] = np.eye(self.observation_dim)
        return c


# --------------------------------------------------------------------------------------------- renderer


@runtime_checkable
class Renderer(Protocol):
    """Renders simple-model states under a randomized appearance (domain randomization).

    Appearance and state are separate inputs so that "the same states under the same appearance" is a
    well-defined, testable thing: ``render(states, sample_appearance(rng, B))`` is deterministic given the
    rng's seed, and rendering a batch equals rendering its rows one at a time.
    """

    image_spec: ImageSpec

    def sample_appearance(self, rng: np.random.Generator, count: int) -> Mapping[str, np.ndarray]:
        """``count`` independent appearances: a mapping of arrays whose first axis has length ``count``."""
        ...

    def render(self, states: np.ndarray, appearance: Mapping[str, np.ndarray]) -> np.ndarray:
        """Images ``float32 [B, C, H, W]`` of ``states [B, n]``, row i drawn with appearance row i."""
        ...


@dataclass(frozen=True)
class RendererSpec:
    """A renderer for one simple model, drawn from one named camera.

    A renderer is paired with an environment when their ``camera`` names and ``image_spec`` agree: the
    camera name says the renderer reproduces that environment's viewpoint (the same world-to-pixel map).
    """

    name: str
    model: str
    camera: str
    image_spec: ImageSpec
    factory: Callable[[], Renderer] | str
    description: str = ""

    def __post_init__(self) -> None:
        _check_name("RendererSpec", self.name)
        _check_name("RendererSpec.model", self.model)
        _require(isinstance(self.image_spec, ImageSpec), "RendererSpec", self.name, "image_spec must be an ImageSpec")
        _require(bool(self.camera), "RendererSpec", self.name, "camera must be a non-empty string")
        object.__setattr__(self, "factory", _factory("RendererSpec", self.name, "factory", self.factory))


# --------------------------------------------------------------------------------------------- environment

#: ``info`` keys every environment step (and reset) must provide.
REQUIRED_INFO_KEYS: tuple[str, ...] = (
    "goal_reached",  # bool: the task's goal is reached at this step
    "failed",  # bool: a failure event ended the episode (e.g. tether touched the target)
    "failure_reason",  # str | None: which failure event, for metrics
    "events",  # dict[str, bool]: every task event of this step, by name
    "true_state",  # np.ndarray: the simulator's true state, for evaluation only
    "env_cost",  # float: the environment cost c_env(x_t) used by baselines
    "task",  # dict: the task of this episode (goal, etc.), as JSON-able values
)


@runtime_checkable
class ComplexEnv(Protocol):
    """A Gymnasium-style complex system observed through images.

    ``reset(seed=..., options={"task": task})`` starts an episode on a given task (one of ``test_tasks()``,
    or a task drawn from ``seed`` when none is given) and returns ``(observation, info)``.
    ``step(action)`` returns ``(observation, reward, terminated, truncated, info)`` with
    ``reward = -info["env_cost"]``; actions outside ``[action_low, action_high]`` are clipped.
    Observations are ``float32 [C, H, W]`` following ``image_spec``.
    """

    image_spec: ImageSpec
    action_low: np.ndarray
    action_high: np.ndarray
    max_steps: int

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]: ...

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]: ...

    def test_tasks(self) -> list[dict[str, Any]]:
        """The fixed, seeded tasks every evaluation uses (same list on every call and machine)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class EnvSpec:
    """A complex environment.

    ``max_steps`` is the episode time limit; ``camera``/``image_spec`` say which renderers can train a
    perception model for it. ``version`` numbers the task as Gymnasium's ``-v4`` does: raise it in a release
    that changes what a run measures (goal, events, the task cost's terms), so that results stay comparable
    by id. The id is ``name-v<version>`` (:func:`env_id`); a bare name means the latest installed version.
    """

    name: str
    camera: str
    image_spec: ImageSpec
    control_dim: int
    max_steps: int
    factory: Callable[[], ComplexEnv] | str
    description: str = ""
    version: int = 0

    def __post_init__(self) -> None:
        _check_name("EnvSpec", self.name)
        _require(
            isinstance(self.version, int) and not isinstance(self.version, bool) and self.version >= 0,
            "EnvSpec",
            self.name,
            f"version must be an int >= 0, got {self.version!r}",
        )
        _require(isinstance(self.image_spec, ImageSpec), "EnvSpec", self.name, "image_spec must be an ImageSpec")
        _require(bool(self.camera), "EnvSpec", self.name, "camera must be a non-empty string")
        _require(self.control_dim > 0, "EnvSpec", self.name, "control_dim must be > 0")
        _require(self.max_steps > 0, "EnvSpec", self.name, "max_steps must be > 0")
        object.__setattr__(self, "factory", _factory("EnvSpec", self.name, "factory", self.factory))

    @property
    def id(self) -> str:
        """The versioned id, e.g. ``tether-v1``."""
        return env_id(self.name, self.version)


_ENV_ID = re.compile(r"^(?P<name>[a-z][a-z0-9_]*)-v(?P<version>\d+)$")


def env_id(name: str, version: int) -> str:
    """``tether``, 1 → ``tether-v1``."""
    return f"{name}-v{version}"


def parse_env_id(text: str) -> tuple[str, int | None]:
    """``tether-v1`` → (``tether``, 1); a bare ``tether`` → (``tether``, None), meaning the latest version."""
    match = _ENV_ID.match(text)
    return (match["name"], int(match["version"])) if match else (text, None)


# --------------------------------------------------------------------------------------------- learned transition


@runtime_checkable
class TransitionModel(Protocol):
    """What the filter and MPPI consume: the learned correction to the simple model's transition.

    It lives here, below ``filtering``, ``control`` and ``learning``, so that the filter and the planner take
    any such model (the GP of :mod:`lvspc_core.learning.gp`, a fixed noise in tests) without importing learning.
    """

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``μ_f(z[N, n], u[N, k]) → [N, n]``; exactly zero for the full variant."""
        ...

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs: Sequence[int] | None = None) -> torch.Tensor:
        """``diag Q(z[N, n], u[N, k]) → [N, n]`` through the fast cached path; with ``outputs``, only those
        columns ``[N, len(outputs)]`` (each output is its own GP, so the others are not computed)."""
        ...


# --------------------------------------------------------------------------------------------- task cost


@dataclass(frozen=True)
class TaskTerms:
    """A task's per-step cost terms on predicted states, named, each ``[..., T]``.

    ``gated`` are the terms the goal memory δ_g multiplies (they stop counting once the goal was reached at an
    earlier step); ``ungated`` count at every step. The core adds β·penalty(σᶻ) and sums
    (:mod:`lvspc_core.control.cost`), so a plugin never writes δ_g, the uncertainty term or the sum.
    """

    gated: Mapping[str, torch.Tensor]
    ungated: Mapping[str, torch.Tensor] = field(default_factory=dict)


class TaskCost(Protocol):
    """What a plugin's cost factory returns for one task: the task's terms on ``z [..., T, n]`` and the goal."""

    def task_terms(self, z: torch.Tensor) -> TaskTerms: ...

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: state z_t is inside the goal region."""
        ...

    def goal_state(self) -> torch.Tensor:
        """A state ``[n]`` inside the goal region (lets the contract suite check ``reached``)."""
        ...


class TrajectoryCost(Protocol):
    """The LVSPC cost c(z, σᶻ, u) of a batch of predicted trajectories for one task, as MPPI scores it.

    ``__call__(z [K, T, n], sigma [K, T, n], u [K, T, k], beta)`` returns the total ``[K]``; ``sigma`` holds
    the GP's one-step standard deviations (zeros without a GP). ``sigma_entries`` names the state entries whose
    σ the cost reads (None: every entry): MPPI evaluates the GP's variance for those outputs only (the online
    loop's dominant cost) and passes NaN in the others. :class:`lvspc_core.control.cost.PlanningCost` is the
    one the runner builds from a :class:`TaskCostSpec`.
    """

    sigma_entries: tuple[int, ...] | None

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor: ...


def sigma_entries_of(cost: TrajectoryCost, state_dim: int) -> tuple[int, ...] | None:
    """The cost's ``sigma_entries``, validated against ``state_dim``; None when it reads every entry.

    :class:`~lvspc_core.control.cost.PlanningCost` always has it (its spec's field); a plain callable cost (a
    test's, a benchmark's) without one reads every entry.
    """
    entries = getattr(cost, "sigma_entries", None)
    if entries is None:
        return None
    declared = tuple(entries)
    if not declared or not all(isinstance(i, int) and 0 <= i < state_dim for i in declared) or len(set(declared)) != len(declared):
        raise ValueError(
            f"{type(cost).__name__}.sigma_entries = {entries!r}: expected distinct state indices in [0, {state_dim}), "
            "or None to read every entry"
        )
    return None if len(declared) == state_dim else tuple(sorted(declared))


def cost_id(env: str, env_version: int, name: str) -> str:
    """``tether``, 2, ``cartpole_paper`` → ``tether-v2/cartpole_paper``."""
    return f"{env_id(env, env_version)}/{name}"


@dataclass(frozen=True)
class TaskCostSpec:
    """A task cost for one version of an environment and one simple model.

    ``factory(task, device, dtype)`` builds the :class:`TaskCost` of one episode's task (``info["task"]`` of the
    env): its terms and goal; the core applies the paper's rule to them (:mod:`lvspc_core.control.cost`).
    The cost is filed under ``id`` = ``env-vN/name`` (``tether-v2/cartpole``): a new env version needs its own
    cost, so a version's runs keep the cost they were made with. ``name`` defaults to the model's (the pair's
    default cost); other names (``cartpole_paper``) are chosen per run with ``--cost``.
    ``sigma_entries``: the state entries whose σᶻ the uncertainty term β·‖σᶻ[sigma_entries]‖ reads (None: all).
    ``beta_max`` is the final uncertainty weight for this pair, reached by the runner's linear ramp over the
    first episodes. It only means something in the units of the cost's other terms: the paper's 2.0 (tether)
    is kept, its 1000 (rope) became 30 in metres (lvspc_rope/cost.py). ``temperature`` is MPPI's λ for this cost: the weights
    are exp(−S/λ), so λ only means something against the spread of this cost's trajectory totals, which the
    cost's author knows (the paper gives none). The runner uses it unless ``mppi.temperature`` is set.
    """

    env: str
    model: str
    factory: Callable[[Mapping[str, Any], "torch.device", "torch.dtype"], TaskCost] | str
    beta_max: float
    description: str = ""
    temperature: float = 1.0
    env_version: int = 0
    name: str = ""
    sigma_entries: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        _check_name("TaskCostSpec.env", self.env)
        _check_name("TaskCostSpec.model", self.model)
        if not self.name:
            object.__setattr__(self, "name", self.model)
        _check_name("TaskCostSpec.name", self.name)
        where = cost_id(self.env, self.env_version, self.name) if isinstance(self.env_version, int) else self.env
        _require(
            isinstance(self.env_version, int) and not isinstance(self.env_version, bool) and self.env_version >= 0,
            "TaskCostSpec",
            where,
            f"env_version must be an int >= 0, got {self.env_version!r}",
        )
        _require(
            self.beta_max >= 0 and math.isfinite(self.beta_max),
            "TaskCostSpec",
            where,
            "beta_max must be finite and >= 0",
        )
        _require(
            self.temperature > 0 and math.isfinite(self.temperature),
            "TaskCostSpec",
            where,
            "temperature must be finite and > 0",
        )
        if self.sigma_entries is not None:
            entries = tuple(self.sigma_entries)
            _require(
                bool(entries)
                and all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in entries)
                and len(set(entries)) == len(entries),
                "TaskCostSpec",
                where,
                f"sigma_entries must be distinct state indices >= 0, or None for every entry; got {self.sigma_entries!r}",
            )
            object.__setattr__(self, "sigma_entries", entries)
        object.__setattr__(self, "factory", _factory("TaskCostSpec", where, "factory", self.factory))

    @property
    def id(self) -> str:
        """The versioned id, e.g. ``tether-v2/cartpole``."""
        return cost_id(self.env, self.env_version, self.name)

    @property
    def env_id(self) -> str:
        """The env version this cost serves, e.g. ``tether-v2``."""
        return env_id(self.env, self.env_version)


# --------------------------------------------------------------------------------------------- baselines


@dataclass(frozen=True)
class BaselineContext:
    """What a baseline agent is built from: the env's spaces as the Gymnasium bridge exposes them."""

    observation_shape: tuple[int, int, int]  # (C, H, W) of ONE uint8 frame (the rope: RGBD as 4 channels)
    action_low: np.ndarray  # float32 [k]
    action_high: np.ndarray  # float32 [k]
    hyperparameters: Mapping[str, Any]  # the chosen preset's values after --set overrides
    seed: int
    device: torch.device


@runtime_checkable
class BaselineAgent(Protocol):
    """A model-free or model-based RL agent trained directly on the complex env, one decision at a time.

    Observations are the Gymnasium bridge's ``uint8 [C, H, W]`` frames. The harness repeats each action
    ``action_repeat`` env steps and passes the summed reward; evaluations call only ``reset`` and
    ``act(explore=False)``, never ``observe``. ``state_dict`` holds ONLY nested dict/list/tuple of torch
    tensors, numpy arrays and str/int/float/bool/None (networks, optimisers, replay buffer, RNG states,
    counters), so a run resumes from a file that cannot execute code.
    """

    action_repeat: int

    def reset(self, observation: np.ndarray) -> None:
        """Start of an episode (frame stacks restart)."""
        ...

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        """``uint8 [C, H, W]`` → an action inside the env's bounds."""
        ...

    def observe(
        self, action: np.ndarray, reward: float, next_observation: np.ndarray, terminated: bool, truncated: bool
    ) -> dict[str, float]:
        """Store one decision's transition and run the gradient updates due now; returns their losses."""
        ...

    def end_episode(self) -> dict[str, float]:
        """Updates due at an episode's end (PlaNet); returns their losses."""
        ...

    def fine_tune(self, learning_rate: float) -> None:
        """Pre-training on the simple system is over: every optimiser steps at ``learning_rate`` from now.

        The harness calls it after pre-training and again after each resume of a pre-trained run, so it
        must be idempotent (the paper fine-tunes both baselines at 1e-4).
        """
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None: ...


#: The presets every baseline provides, as ``lvspc baseline --preset`` names them.
BASELINE_PRESETS: tuple[str, ...] = ("smoke", "quick", "paper")

_HYPERPARAMETER_TYPES = (bool, int, float, str, type(None))


@dataclass(frozen=True)
class BaselineSpec:
    """An RL baseline trained directly on a complex env (the paper's CURL and PlaNet).

    ``presets`` maps each of :data:`BASELINE_PRESETS` to hyperparameters; every preset has the same keys,
    so ``--set key=value`` means the same thing under each, and values are JSON scalars (they are stored in
    the run's config.json). ``warmup_steps(hyperparameters, time_limit)`` is at most how many env steps the
    agent acts at random before it first learns (None: it has no warm-up); the harness refuses a run it
    would mostly fill.
    """

    name: str
    factory: Callable[[BaselineContext], BaselineAgent] | str
    presets: Mapping[str, Mapping[str, Any]]
    description: str = ""
    warmup_steps: Callable[[Mapping[str, Any], int], int] | None = None

    def __post_init__(self) -> None:
        _check_name("BaselineSpec", self.name)
        object.__setattr__(self, "factory", _factory("BaselineSpec", self.name, "factory", self.factory))
        _require(isinstance(self.presets, Mapping), "BaselineSpec", self.name, "presets must be a mapping")
        missing = [p for p in BASELINE_PRESETS if p not in self.presets]
        _require(not missing, "BaselineSpec", self.name, f"presets {missing} are missing; provide {list(BASELINE_PRESETS)}")
        keys = {name: set(values) for name, values in self.presets.items()}
        first = keys[BASELINE_PRESETS[0]]
        for preset, values in self.presets.items():
            _require(
                keys[preset] == first,
                "BaselineSpec",
                self.name,
                f"preset {preset!r} has keys {sorted(keys[preset] ^ first)} that preset {BASELINE_PRESETS[0]!r} "
                "does not share; every preset needs the same keys",
            )
            bad = sorted(k for k, v in values.items() if not isinstance(v, _HYPERPARAMETER_TYPES))
            _require(
                not bad,
                "BaselineSpec",
                self.name,
                f"preset {preset!r}: values of {bad} must be bool, int, float, str or None",
            )


#: The four component kinds, as the CLI and the contract suite name them.
KINDS: tuple[str, ...] = ("model", "renderer", "env", "cost")

Spec = SimpleModel | RendererSpec | EnvSpec | TaskCostSpec

SPEC_TYPES: Mapping[str, type] = {
    "model": SimpleModel,
    "renderer": RendererSpec,
    "env": EnvSpec,
    "cost": TaskCostSpec,
}


#: Every kind the plugin registry holds: the four contract kinds and the baselines compared against LVSPC.
REGISTRY_KINDS: tuple[str, ...] = (*KINDS, "baseline")

REGISTRY_TYPES: Mapping[str, type] = {**SPEC_TYPES, "baseline": BaselineSpec}


def kind_of(spec: object) -> str:
    for kind, cls in SPEC_TYPES.items():
        if isinstance(spec, cls):
            return kind
    raise SpecError(f"{type(spec).__name__} is not one of the spec types {sorted(t.__name__ for t in SPEC_TYPES.values())}")


@dataclass(frozen=True)
class Pairing:
    """The components the runner wires for ``--model M --env E``."""

    model: SimpleModel
    renderer: RendererSpec
    env: EnvSpec
    cost: TaskCostSpec
    providers: Mapping[str, str] = field(default_factory=dict)

