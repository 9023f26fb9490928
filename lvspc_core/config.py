"""Run configuration: pydantic models, the ``paper`` / ``quick`` / ``smoke`` presets, TOML and CLI overrides.

Resolution order (later wins): the preset's values → a TOML file (``--config FILE``) → command-line options.
Every section is its own model so a stage receives only what it needs. An invalid value is a
:class:`ConfigError` that names the field (dotted path), the value, and what is allowed.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from lvspc_core.variants import VARIANT_NAMES

VariantName = Literal[VARIANT_NAMES]  # type: ignore[valid-type]  # the names of lvspc_core.variants.VARIANTS
Device = Literal["cpu", "cuda", "auto"]
DType = Literal["float32", "float64"]
PresetName = Literal["paper", "quick", "smoke"]


def _list_as_tuple(value: Any) -> Any:
    """TOML and JSON have no tuples: a list given for a tuple field is taken as one (strict mode refuses lists)."""
    return tuple(value) if isinstance(value, list) else value


# Strict models (no "3" → 3 from a TOML file), but tuple fields still take the lists TOML, --set and config.json give.
IntTuple = Annotated[tuple[int, ...], BeforeValidator(_list_as_tuple)]
StrTuple = Annotated[tuple[str, ...], BeforeValidator(_list_as_tuple)]
Channels = Annotated[int, Field(ge=1)]
IntTuple4 = Annotated[tuple[Channels, Channels, Channels, Channels], BeforeValidator(_list_as_tuple)]
#: Every model refuses NaN and ±infinity for its floats (``kappa=NaN``, ``lr=Infinity`` are input errors).
_STRICT = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class ConfigError(ValueError):
    """An invalid configuration: the message names each bad field, its value and what is allowed."""


class _Section(BaseModel):
    model_config = _STRICT


class PerceptionConfig(_Section):
    """Offline data collection and the probabilistic CNN ensemble (paper: Simple Model Data, Architectures)."""

    trajectories: int = Field(5000, ge=1, description="simple-model rollouts with random actions, rendered for the training set")
    steps: int = Field(20, ge=1, description="time steps per rollout (frames = trajectories * steps)")
    chunk_size: int = Field(2000, ge=1, description="frames per compressed dataset chunk")
    members: int = Field(10, ge=1, description="ensemble size M")
    conv_channels: IntTuple4 = Field((32, 64, 128, 256), description="output channels of the 4 conv layers (3x3, stride 2) of each image stream")
    hidden: int = Field(2048, ge=1, description="fully connected units after a single stream's convs")
    stream_hidden: int = Field(512, ge=1, description="units after each stream's convs (multi-stream images)")
    merge_hidden: int = Field(1024, ge=1, description="units after merging the streams (multi-stream images)")
    epochs: int = Field(20, ge=1, description="upper bound on training epochs (early stopping may end sooner)")
    patience: int = Field(3, ge=1, description="early stopping: epochs without validation improvement")
    batch_size: int = Field(64, ge=1, description="images per member per optimiser step")
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (paper: 1e-3)")
    nll_beta: float = Field(
        0.0, ge=0, le=1, description="β-NLL weight stop_grad(σ²)^β on each element's NLL (0: the paper's plain NLL)"
    )
    val_fraction: float = Field(0.1, gt=0, lt=1, description="share of trajectories held out for validation")
    min_std: float = Field(
        1e-3, gt=0, description="floor on each member's predicted standard deviation (in label-std units)"
    )
    randomize_parameters: bool = Field(
        True, description="collection: draw rho uniformly within its bounds per trajectory (else nominal rho)"
    )
    train_backend: Literal["auto", "loop", "grouped"] = Field(
        "auto", description="training form: member loop, grouped convolutions, or auto (loop on CPU, grouped on GPU)"
    )
    shuffle_buffer_chunks: int = Field(4, ge=1, description="dataset chunks decompressed and shuffled together")
    cpu_threads: int | None = Field(
        None, ge=1, description="torch threads for CPU training (None: 1 for tiny nets, else every core; set it on shared cores)"
    )


class FilterConfig(_Section):
    """GP-UKF (scaled unscented transform of Wan & van der Merwe: λ = α²(n+κ) − n)."""

    alpha: float = Field(1.0, gt=0, le=1, description="α: sigma-point spread around the mean (dimensionless; 1: the unscaled transform)")
    beta: float = Field(2.0, ge=0, description="β: prior-knowledge weight of the centre point's covariance (dimensionless; 2 is optimal for Gaussians)")
    kappa: float = Field(0.0, description="κ: secondary scaling of the spread (dimensionless)")
    process_noise_floor: float = Field(1e-4, ge=0, description="variance added to every diagonal entry of the process noise Q, in squared units of each state entry (z's own units); without a GP Q is this floor alone")
    sample_observation: bool = Field(True, description="Algorithm 2: feed the filter a sample y ~ N(μʸ, σʸ²) (False: the ensemble's mean μʸ)")


class MPPIConfig(_Section):
    """Model Predictive Path Integral control (paper: K = 1000, T = 40, no control cost)."""

    samples: int = Field(1000, ge=1, description="K: sampled control sequences per command")
    horizon: int = Field(40, ge=1, description="T: control steps per sampled sequence (each the model's dt long)")
    temperature: float | None = Field(
        None, gt=0, description="λ of the path-integral weights exp(−S/λ), in the units of the cost's trajectory totals S (None: the task cost's, TaskCostSpec.temperature)"
    )
    noise_std: float = Field(0.5, gt=0, description="exploration noise std, relative: a fraction of each control's half-range (upper − lower) / 2 from the model's control bounds, not an absolute value")
    iterations: int = Field(1, ge=1, description="MPPI refinement iterations per command")
    rollout_threads: int = Field(
        1,
        ge=0,
        description=(
            "torch threads for the mean rollout and the cost, elementwise ops on K values (0: torch's setting); "
            "the GP variance, a matmul, keeps torch's setting (on 2 CPU cores a 2nd thread makes the rollout 3× slower)"
        ),
    )
    variance_stride: int = Field(
        1,
        ge=1,
        description="evaluate the GP's σ on every s-th rollout step and the last, interpolate between (1: exact)",
    )


class SysIdConfig(_Section):
    """Maximum-likelihood system identification on high-certainty windows (paper: System Identification)."""

    window: int = Field(10, ge=2, description="L: steps per sub-trajectory window (below the episode length max_steps)")
    uncertainty_threshold: float = Field(
        0.05,
        gt=0,
        description=(
            "α: windows whose mean σʸ exceeds it are not used; absolute, in the units of the labels y = z[:m] "
            "(the ensemble's σʸ, averaged over the window's steps and all m entries), so scale it with y: "
            "perception.json's val_mean_sigma is σʸ on the simple model's own images, a floor for α"
        ),
    )
    max_iterations: int = Field(200, ge=1, description="IPOPT iterations per solve")
    max_windows: int = Field(200, ge=1, description="only the most recent windows that pass α are used, at most this many")
    significance: float | None = Field(
        0.05,
        gt=0,
        lt=1,
        description=(
            "keep the current ρ unless the likelihood-ratio test of the fitted ρ against it rejects it at this "
            "level (χ² with dim ρ degrees of freedom); None: always take the maximum-likelihood ρ, as the paper"
        ),
    )


class GPConfig(_Section):
    """The PPGP transition-uncertainty GP (paper: 200 inducing points, RBF-ARD, lr 1e-2)."""

    inducing_points: int = Field(200, ge=1, description="inducing points of the sparse GP (per output dimension)")
    lr: float = Field(1e-2, gt=0, description="Adam learning rate of a fit (paper: 1e-2)")
    iterations: int = Field(300, ge=1, description="optimiser steps per fit (after each episode)")
    observation_samples: int = Field(4, ge=1, description="reparameterised samples of y per ELBO evaluation")
    fast_variance: Literal["exact", "lowrank"] = Field("exact", description="how MPPI evaluates the GP's σᶻ: exact, or a rank-lowrank_rank approximation")
    lowrank_rank: int = Field(32, ge=1, description="rank of the low-rank variance path (fast_variance = \"lowrank\")")
    objective: Literal["elbo", "marginal"] = Field(
        "marginal",
        description=(
            "elbo: the paper's ELBO over the GP-UKF filtering distribution; marginal: the objective that ELBO "
            "bounds, log p(y_1:T | u), by the filter's innovations (the ELBO leaves Q on unobserved states free)"
        ),
    )
    window: int = Field(20, ge=2, description="steps per training window (trajectories are cut, overlapping 1)")
    batch_windows: int = Field(32, ge=1, description="windows per Adam step (bounds a fit's cost whatever |D|)")
    fit_threads: int = Field(
        1, ge=0, description="torch intra-op threads during a fit (0: leave torch's setting); its ops are small"
    )


#: RunConfig fields that do not change what a run computes (where files live, which device, what is recorded, how
#: the dynamics are executed):
#: a resumed run may take new values for them (``runner.run(..., resume_overrides=...)``, sweeps).
RESUME_FREE_FIELDS = frozenset({"cache_dir", "compile_dynamics", "device", "perception_checkpoint", "record_episodes", "tensorboard"})


class RunConfig(BaseModel):
    """Everything one ``lvspc run`` needs; stored resolved in the run directory."""

    model_config = _STRICT

    model: str = Field("cartpole", description="the simple model's name (`lvspc plugins` lists them)")
    env: str = Field("tether", description="the complex env: a versioned id (tether-v2) or a bare name (its latest version)")
    variant: VariantName = Field("full", description="what the run learns (docs/experiments.md)")
    cost: str | None = Field(None, description="the task cost of the env and model to plan with (None: the model's own; `lvspc plugins` lists them)")
    preset: PresetName = Field("quick", description="the base values every other setting starts from")
    episodes: int = Field(20, ge=1, description="training episodes K")
    seed: int = Field(0, ge=0, description="seed of the online loop: each episode's reset seed and torch's generator (filter samples, MPPI noise)")
    device: Device = Field("auto", description="torch device of the online loop (auto: CUDA if available)")
    dtype: DType = Field("float32", description="torch dtype of the online loop")
    compile_dynamics: bool = Field(
        False,
        description=(
            "run the generated dynamics through torch.compile (SymbolicDynamics.fused): rollouts ~3× faster, "
            "compiled once per process and input kind (seconds from the on-disk cache); needs a C++ compiler on "
            "CPU, else it warns and runs eagerly"
        ),
    )
    eval_every: int = Field(5, ge=1, description="evaluate on the env's test tasks every N episodes")
    eval_tasks: int | None = Field(None, ge=1, description="first N test tasks per evaluation (None: all)")
    max_steps: int | None = Field(None, ge=1, description="episode time limit (None: the env's)")
    beta_max: float | None = Field(None, ge=0, description="final uncertainty weight β of the cost's uncertainty term, in the cost's units (None: the cost's TaskCostSpec.beta_max)")
    beta_ramp_episodes: int = Field(10, ge=0, description="β rises linearly from 0 to β_max over these")
    perception_seed: int = Field(0, ge=0, description="seed of data collection and training (shared across runs)")
    perception_checkpoint: str | None = Field(None, description="use this ensemble checkpoint (None: cache)")
    cache_dir: str | None = Field(None, description="where trained ensembles are cached (None: $LVSPC_CACHE or ~/.cache/lvspc)")
    record_episodes: IntTuple = Field(
        (), description="training episodes (1..episodes) whose frames (image, μʸ, σʸ, belief, MPPI plan) are saved for videos"
    )
    switch_models: StrTuple = Field(
        (),
        description=(
            "other simple models (NAME or NAME=ENSEMBLE_CHECKPOINT) to switch to online: each decision uses the model "
            "whose ensemble is most confident on the image (docs/switching.md)"
        ),
    )
    tensorboard: bool = Field(
        True, description="write TensorBoard scalars of the records to OUT/tb/ when tensorboard is installed (a live view; the jsonl files stay the record)"
    )
    perception: PerceptionConfig = PerceptionConfig()
    filter: FilterConfig = FilterConfig()
    mppi: MPPIConfig = MPPIConfig()
    sysid: SysIdConfig = SysIdConfig()
    gp: GPConfig = GPConfig()

    @property
    def models_label(self) -> str:
        """The model, or with ``switch_models`` "first+second+..." (how progress lines and reports name the run)."""
        return models_label(self.model, self.switch_models)

    @property
    def switch_entries(self) -> list[tuple[str, str | None]]:
        """``switch_models`` as (model, its ensemble checkpoint or None for the cache)."""
        return [(name, checkpoint or None) for name, _, checkpoint in (entry.partition("=") for entry in self.switch_models)]

    @model_validator(mode="after")
    def _fields_agree(self) -> RunConfig:
        if self.max_steps is not None and self.sysid.window >= self.max_steps:
            raise ValueError(f"sysid.window ({self.sysid.window}) must be below max_steps ({self.max_steps})")
        names = [name for name, _ in self.switch_entries]
        if self.model in names or len(set(names)) != len(names) or not all(names):
            raise ValueError(f"switch_models {list(self.switch_models)} must name other models than {self.model!r}, each once")
        if self.switch_models and self.record_episodes:
            raise ValueError("record_episodes is not available with switch_models (a video shows one model's belief); drop one of them")
        outside = [e for e in self.record_episodes if not 1 <= e <= self.episodes]
        if outside:
            raise ValueError(f"record_episodes {outside} lie outside the run's episodes 1..{self.episodes}")
        return self


@dataclass(frozen=True)
class PerceptionSource:
    """Where a run's ensemble comes from: the checkpoint given, else the cache entry that the perception section
    and its seed determine (trained there once). Equal sources share one ensemble."""

    settings: PerceptionConfig
    seed: int
    cache_dir: Path | None = None  # None: $LVSPC_CACHE or ~/.cache/lvspc
    checkpoint: Path | None = None

    @classmethod
    def of(cls, config: RunConfig) -> PerceptionSource:
        return cls(
            config.perception,
            config.perception_seed,
            Path(config.cache_dir) if config.cache_dir else None,
            Path(config.perception_checkpoint) if config.perception_checkpoint else None,
        )


def models_label(model: str, switch_models: Iterable[str]) -> str:
    """``model``, or "model+other+..." for a run that switches between models (entries NAME or NAME=CHECKPOINT)."""
    return "+".join([model, *(str(entry).partition("=")[0] for entry in switch_models)])


#: Preset overrides of the defaults above (the defaults are the paper's values where the paper gives one).
PRESETS: dict[str, dict[str, Any]] = {
    # compile_dynamics: rollouts 3× and the GP fit's backward 5× faster, for ~1–2 min of compiling on a machine's
    # first run (seconds after, from inductor's cache; docs/performance.md). smoke, for tests, stays eager.
    "paper": {"episodes": 20, "compile_dynamics": True},
    "quick": {
        "episodes": 10,
        "compile_dynamics": True,
        "perception": {
            "trajectories": 1500,
            "steps": 20,
            "members": 5,
            "conv_channels": (16, 32, 32, 64),
            "hidden": 256,
            "stream_hidden": 128,
            "merge_hidden": 256,
            "epochs": 6,
            "patience": 2,
            # β-NLL: on the same 6 epochs, mass-x RMSE 4.0 % → 2.9 % of the width (docs/perception.md)
            "nll_beta": 0.5,
        },
        # K and T as in the paper; the GP's σ is the CPU's bottleneck (docs/performance.md), so quick uses
        # 100 inducing points. σ at every rollout step (exact): with the compiled dynamics that step takes
        # ~70 ms, so the stride (no measurable effect on success either; ibid.) is not needed.
        "mppi": {"samples": 1000, "horizon": 40},
        "gp": {"iterations": 150, "inducing_points": 100},
        "sysid": {"max_iterations": 100},
    },
    "smoke": {
        "episodes": 2,
        "eval_every": 2,
        "eval_tasks": 2,
        "max_steps": 25,
        "beta_ramp_episodes": 2,
        "perception": {
            "trajectories": 40,
            "steps": 10,
            "chunk_size": 100,
            "members": 2,
            "conv_channels": (4, 8, 8, 8),
            "hidden": 16,
            "stream_hidden": 16,
            "merge_hidden": 16,
            "epochs": 1,
        },
        "mppi": {"samples": 64, "horizon": 10},
        "sysid": {"window": 5, "max_iterations": 10},
        "gp": {"inducing_points": 16, "iterations": 10, "observation_samples": 1},
    },
}


def _merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _nest(dotted: Mapping[str, Any]) -> dict[str, Any]:
    """``{"mppi.samples": 10}`` → ``{"mppi": {"samples": 10}}``."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def _format_error(err: ValidationError) -> str:
    """Each bad field as ``where = value: why``; a check across fields (no single field) gives its reason only,
    never the whole configuration it was handed."""
    lines = []
    for e in err.errors():
        where = ".".join(str(p) for p in e["loc"])
        message = e["msg"].removeprefix("Value error, ")
        lines.append(f"  {where} = {_short(e.get('input'))}: {message}" if where else f"  {message}")
    return "invalid configuration:\n" + "\n".join(lines)


def _short(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {str(path)!r} does not exist") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not UTF-8 text ({exc.reason} at byte {exc.start}); save it as UTF-8") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from exc


def resolve_config(
    preset: str | None = None,
    file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> RunConfig:
    """Preset → TOML file → overrides (dotted keys allowed, ``None`` values ignored) → validated RunConfig."""
    from_file = load_toml(file) if file is not None else {}
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    chosen = given.get("preset") or preset or from_file.get("preset") or "quick"
    if chosen not in PRESETS:
        raise ConfigError(f"  preset = {chosen!r}: unknown preset; choose one of {sorted(PRESETS)}")
    data = _merge(PRESETS[chosen], from_file)
    data = _merge(data, _nest(given))
    data["preset"] = chosen
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc)) from None


def config_to_dict(config: RunConfig) -> dict[str, Any]:
    """JSON-able form (what the run directory stores and ``--config`` accepts back)."""
    return config.model_dump(mode="json")
