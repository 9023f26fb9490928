"""What every contract check receives: one :class:`Subject`, the component under test and its companions.

Some contracts need a second component to be testable: a renderer draws states of its simple model, a cost is
sized by its model and built for one task (normally its env's first test task). A check asks the subject for
the companion it needs (:meth:`Subject.paired_model`, :meth:`Subject.paired_task`), which fails the check with
a message saying what is missing, so every check has the one signature ``check(subject)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from lvspc_core.contracts.specs import EnvSpec, RendererSpec, SimpleModel, TaskCostSpec, kind_of

S = TypeVar("S", SimpleModel, RendererSpec, EnvSpec, TaskCostSpec)


@dataclass(frozen=True)
class Subject(Generic[S]):
    """One component under test plus the companions its checks may ask for."""

    spec: S
    model: SimpleModel | None = None
    env: EnvSpec | None = None
    task: Mapping[str, Any] | None = None

    @property
    def kind(self) -> str:
        return kind_of(self.spec)

    @property
    def name(self) -> str:
        """The spec's name; a cost's is ``env/name`` (``tether/cartpole_paper``), like an env's without its version."""
        spec = self.spec
        return f"{spec.env}/{spec.name}" if isinstance(spec, TaskCostSpec) else spec.name

    @property
    def id(self) -> str:
        """A pytest-friendly name: ``toy_track/toy_integrator`` becomes ``toy_track_toy_integrator``."""
        return self.name.replace("/", "_")

    def paired_model(self) -> SimpleModel:
        """The simple model the spec names in its ``model`` field (a renderer's or a cost's), as given."""
        wanted = getattr(self.spec, "model", None)
        if self.model is None:
            raise AssertionError(f"{self.kind} {self.name!r} needs its model {wanted!r} to be checked")
        if self.model.name != wanted:
            raise AssertionError(f"{self.kind} {self.name!r} is for model {wanted!r}, but model {self.model.name!r} was given")
        return self.model

    def paired_task(self) -> Mapping[str, Any]:
        """The given task, else the first test task of the given env (built, asked, closed)."""
        if self.task is not None:
            return self.task
        if self.env is None:
            wanted = getattr(self.spec, "env", None)
            raise AssertionError(f"{self.kind} {self.name!r} needs a task, or its env {wanted!r}, to be checked")
        env = self.env.factory()
        try:
            tasks = env.test_tasks()
        finally:
            env.close()
        if not tasks:
            raise AssertionError(f"env {self.env.name!r} has no test tasks to build {self.kind} {self.name!r} with")
        return tasks[0]
