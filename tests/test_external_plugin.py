"""The plugin guide's package, built and pip-installed from a temporary directory, is discovered as is.

The package is assembled from the files in ``docs/plugin-guide.md`` (each fenced block preceded by
``<!-- file: PATH -->``), so the guide's code is known to work. Nothing in the core names the plugin: it
declares an entry point in group ``lvspc`` and uses only the public API. It is installed with
``pip install --target`` into a temporary site directory put on ``PYTHONPATH`` rather than into the shared
virtual environment, so that concurrent test runs never see it and a crash cannot leave it installed; for
discovery the two are the same (a ``.dist-info`` with ``entry_points.txt`` on ``sys.path``).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lvspc_core.testing import checks_for

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "plugin-guide.md"
FILE_BLOCK = re.compile(r"<!-- file: (?P<path>\S+) -->\s*\n```\w*\n(?P<body>.*?)\n```", re.S)


def guide_files() -> dict[str, str]:
    return {m["path"]: m["body"] + "\n" for m in FILE_BLOCK.finditer(GUIDE.read_text())}


def test_the_guide_contains_a_whole_package() -> None:
    assert set(guide_files()) == {"pyproject.toml", "lvspc_sled/plugin.py", "tests/test_contract.py"}


@pytest.mark.slow
def test_pip_installed_guide_plugin_is_discovered_checked_and_tested(tmp_path: Path) -> None:
    package = tmp_path / "lvspc-sled"
    for path, body in guide_files().items():
        (package / path).parent.mkdir(parents=True, exist_ok=True)
        (package / path).write_text(body)
    (package / "lvspc_sled" / "__init__.py").write_text("")
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
         "--no-build-isolation", "--no-index", "--target", str(site), str(package)],
        check=True, capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert any(p.name.startswith("lvspc_sled-0.1.0") for p in site.glob("*.dist-info"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH")) if p)}
    # `lvspc plugins --json` then `lvspc check sled`, in one fresh interpreter (imports are paid once)
    script = (
        "import sys; from lvspc_core.cli import main; a = main(['plugins', '--json']); print('=' * 8); "
        "sys.exit(a or main(['check', 'sled']))"
    )
    cli = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert cli.returncode == 0, cli.stdout + cli.stderr
    listing, checked = cli.stdout.split("=" * 8 + "\n")
    [sled] = [c for c in json.loads(listing)["components"] if c["name"] == "sled"]
    assert (sled["kind"], sled["distribution"], sled["version"], sled["plugin"]) == ("model", "lvspc-sled", "0.1.0", "sled")
    assert "PASS  sled-check_torch_gradients_match_jacobian" in checked
    assert not [line for line in checked.splitlines() if line.startswith("FAIL")]

    tests = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(package), str(package / "tests")],
        capture_output=True, text=True, env=env, timeout=300, cwd=package,
    )
    assert tests.returncode == 0, tests.stdout + tests.stderr
    assert f"{len(checks_for('model')) + 1} passed" in tests.stdout  # every model check + the registry test
