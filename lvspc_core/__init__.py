"""lvspc: Learned Visual Similarity Predictive Control (Power & Berenson, RA-L 2021) as a plugin framework.

Importing this package discovers nothing: call :func:`lvspc_core.contracts.registry.load_plugins` when you need
plugins. The folders are the layers, each importing only the ones below it (tests/test_import_graph.py):
``contracts/`` ← the method (``algorithm.py`` and ``perception/ filtering/ control/ learning/``) ←
``bridges/`` and ``testing/`` ← ``harness/`` ← ``diagnostics/`` ← ``cli.py``.
"""

from collections.abc import Mapping
from types import MappingProxyType

from lvspc_core.contracts.hookspecs import hookimpl, hookspec

__all__ = ["PLUGIN_API", "hookimpl", "hookspec", "__version__"]
__version__ = "0.1.0"

#: The core's public API for plugins: the only core modules a plugin, its code or its tests, may import, and
#: what each is for. Everything else may change without notice (tests/test_import_graph.py holds plugins/ to it).
PLUGIN_API: Mapping[str, str] = MappingProxyType(
    {
        "lvspc_core": "hookimpl, the marker of a plugin's hook functions",
        "lvspc_core.contracts.specs": "the typed values a plugin's hooks return (SimpleModel, RendererSpec, EnvSpec, ...)",
        "lvspc_core.contracts.registry": "load_plugins and Registry: the installed components, as the core sees them",
        "lvspc_core.contracts.protocol": "the seeds every learner's episodes and evaluations reset with",
        "lvspc_core.contracts.safe_io": "save_tree / load_tree: a learner's state on disk without pickle",
        "lvspc_core.symbolic": "SymbolicDynamics: a simple model's CasADi dynamics as batched torch",
        "lvspc_core.config": "the configuration sections a component takes (MPPIConfig, PerceptionConfig) and ConfigError",
        "lvspc_core.control.cost": "the paper's cost rule as a planner sees it (PlanningCost, build_cost, goal_memory)",
        "lvspc_core.control.mppi": "MPPI, for a plugin that plans on the true state (an oracle)",
        "lvspc_core.perception.ensemble": "conv_stack, so a pixel baseline's encoder matches the ensemble's convolutions",
        "lvspc_core.bridges.gym_export": "LvspcEnv: an installed env as a Gymnasium env",
        "lvspc_core.bridges.gym_import": "GymnasiumEnv: an existing Gymnasium env as a complex env",
        "lvspc_core.harness.baseline": "resolve_baseline_config, run_baseline, HARNESS_PRESETS: a baseline run end to end",
        "lvspc_core.harness.results": "read_jsonl and RunError: a finished run's records",
        "lvspc_core.testing": "the contract suite (check_plugin, parametrize_with_checks, Subject, BoundCheck)",
    }
)
