"""The public plugin contract of lvspc.

A plugin is a module (or object) with functions marked ``@lvspc_core.hookimpl`` whose names are the hooks
below, exposed through an entry point in the group ``lvspc``::

    [project.entry-points.lvspc]
    cartpole = "lvspc_cartpole.plugin"

Every hook is a *registration* hook: it takes no arguments and returns a list of typed spec objects
(:mod:`lvspc_core.contracts.specs`). The plugin manager validates each returned object when the plugin is loaded; a
wrong type or an invalid spec drops that hook's components, with a load failure naming the plugin and the
hook, and the plugin's other hooks still register. A plugin implements only the hooks it needs. The framework's own plugins use exactly these hooks; nothing is wired
by name.

``docs/hooks.md`` documents every hook with its exact signature; a test keeps the two in step.
"""

from __future__ import annotations

import pluggy

from lvspc_core.contracts.specs import BaselineSpec, EnvSpec, RendererSpec, SimpleModel, TaskCostSpec

PROJECT_NAME = "lvspc"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def lvspc_register_models() -> list[SimpleModel]:
    """Simple models this plugin provides.

    Return a list of :class:`~lvspc_core.contracts.specs.SimpleModel`: state, observation ``y = z[:m]``, control
    bounds, parameters ρ with nominal values and bounds, control period ``dt``, and the dynamics
    ``z' = f̂(z, u, ρ)`` written once with CasADi expressions. Names are unique across installed plugins.
    """


@hookspec
def lvspc_register_renderers() -> list[RendererSpec]:
    """Renderers this plugin provides.

    Return a list of :class:`~lvspc_core.contracts.specs.RendererSpec`: which simple model it draws, from which named
    camera, at which :class:`~lvspc_core.contracts.specs.ImageSpec`, and a factory for the
    :class:`~lvspc_core.contracts.specs.Renderer` (appearance sampling for domain randomization, batched rendering).
    """


@hookspec
def lvspc_register_envs() -> list[EnvSpec]:
    """Complex environments this plugin provides.

    Return a list of :class:`~lvspc_core.contracts.specs.EnvSpec`: the camera and image spec of its observations, the
    control dimension, the episode time limit, the task's version (ids read ``name-v<version>``), and a
    factory for the Gymnasium-style :class:`~lvspc_core.contracts.specs.ComplexEnv`, best named as a ``"module:attr"``
    string so that listing plugins does not import the simulator.
    """


@hookspec
def lvspc_register_costs() -> list[TaskCostSpec]:
    """Task costs this plugin provides, each for one env version and one simple model (id ``env-vN/name``).

    Return a list of :class:`~lvspc_core.contracts.specs.TaskCostSpec`: the pair and env version it serves, its name
    (default: the model's), the final uncertainty weight β_max, the σᶻ entries the uncertainty term reads, and
    a factory that builds the task's terms and goal (:class:`~lvspc_core.contracts.specs.TaskCost`) for one task; the
    core applies the paper's rule to them (:mod:`lvspc_core.control.cost`).
    """


@hookspec
def lvspc_register_baselines() -> list[BaselineSpec]:
    """RL baselines this plugin provides, trained directly on a complex env by ``lvspc baseline``.

    Return a list of :class:`~lvspc_core.contracts.specs.BaselineSpec`: a factory that builds a
    :class:`~lvspc_core.contracts.specs.BaselineAgent` from a :class:`~lvspc_core.contracts.specs.BaselineContext` (the
    Gymnasium bridge's uint8 observation shape, the action bounds, the chosen hyperparameters, seed and
    device), and the ``smoke``, ``quick`` and ``paper`` presets of its hyperparameters.
    """
