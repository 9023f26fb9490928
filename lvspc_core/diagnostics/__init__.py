"""Diagnostics: studies of finished run folders, run as ``lvspc diagnose NAME RUN_DIR [options]``.

Each diagnostic is one module ``lvspc_core/diagnostics/<name>.py`` (no leading underscore) exposing

* ``DESCRIPTION: str``: one line, shown by ``lvspc diagnose --list``;
* ``add_arguments(parser: argparse.ArgumentParser) -> None``: its run-folder positional(s) and options;
* ``run(args: argparse.Namespace) -> int``: the exit status (0 done, 1 a check failed).

They are found with :mod:`pkgutil`, so adding one is adding its file: there is no registry to edit. Shared
loading code (a run's configuration, pairing, records and learned controller) lives in ``_load.py``. A
diagnostic imports its heavy machinery inside ``run`` so that ``--list`` stays quick, and reports a run folder
it cannot read with :class:`~lvspc_core.diagnostics._load.RunLoadError` (one line naming the problem and the fix).
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

REQUIRED = ("DESCRIPTION", "add_arguments", "run")


def names() -> list[str]:
    """The installed diagnostics, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def load(name: str) -> ModuleType:
    """The diagnostic module ``name``; :class:`LookupError` naming the choices when there is none."""
    if name not in names():
        raise LookupError(f"no diagnostic {name!r}; choose one of {', '.join(names())} (see `lvspc diagnose --list`)")
    module = importlib.import_module(f"{__name__}.{name}")
    missing = [attr for attr in REQUIRED if not hasattr(module, attr)]
    if missing:
        raise LookupError(f"diagnostic {name!r} lacks {', '.join(missing)}: a diagnostic module defines {', '.join(REQUIRED)}")
    return module
