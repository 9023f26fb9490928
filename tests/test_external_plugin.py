"""A third-party plugin package, built and pip-installed from a temporary directory, is discovered as is.

Nothing in the core names it: the package declares an entry point in group ``lvspc`` and uses only the public
API (``lvspc_core.hookimpl`` and the specs). It is installed with ``pip install --target`` into a temporary
site directory put on ``PYTHONPATH`` rather than into the shared virtual environment, so that concurrent
test runs never see it and a crash cannot leave it installed; for discovery the two are the same thing
(a ``.dist-info`` with ``entry_points.txt`` on ``sys.path``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PYPROJECT = """
[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "lvspc-hopper-demo"
version = "3.1.4"
dependencies = ["lvspc-core"]

[project.entry-points.lvspc]
hopper = "lvspc_hopper_demo.plugin"

[tool.setuptools]
packages = ["lvspc_hopper_demo"]
"""

PLUGIN = '''
"""A third-party simple model: the toy integrator under another name, registered through the public hook."""
import dataclasses

from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_model


@hookimpl
def lvspc_register_models():
    return [dataclasses.replace(toy_model(), name="hopper", description="external demo model")]
'''


@pytest.mark.slow
def test_pip_installed_external_plugin_is_discovered_and_checked(tmp_path: Path) -> None:
    package = tmp_path / "pkg"
    (package / "lvspc_hopper_demo").mkdir(parents=True)
    (package / "pyproject.toml").write_text(textwrap.dedent(PYPROJECT))
    (package / "lvspc_hopper_demo" / "__init__.py").write_text("")
    (package / "lvspc_hopper_demo" / "plugin.py").write_text(textwrap.dedent(PLUGIN))
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
         "--no-build-isolation", "--no-index", "--target", str(site), str(package)],
        check=True, capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert any(p.name.startswith("lvspc_hopper_demo-3.1.4") for p in site.glob("*.dist-info"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    lvspc = [sys.executable, "-m", "lvspc_core.cli"]

    listed = subprocess.run([*lvspc, "plugins", "--json"], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert listed.returncode == 0, listed.stderr
    components = json.loads(listed.stdout)["components"]
    [hopper] = [c for c in components if c["name"] == "hopper"]
    assert (hopper["kind"], hopper["distribution"], hopper["version"], hopper["plugin"]) == (
        "model", "lvspc-hopper-demo", "3.1.4", "hopper",
    )

    checked = subprocess.run([*lvspc, "check", "hopper"], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "PASS  hopper-check_casadi_torch_agree" in checked.stdout
