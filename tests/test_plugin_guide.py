"""The plugin guide's complete plugin, built and pip-installed from the guide itself, works as documented.

The package is assembled from the files in ``docs/plugin-guide.md`` (each fenced block preceded by
``<!-- file: PATH -->``), so the guide's code cannot rot. Nothing in the core names the plugin: it declares an
entry point in group ``lvspc`` and uses only the public API. It is installed with ``pip install --target`` into
a temporary site directory put on ``PYTHONPATH`` rather than into the shared virtual environment, so that
concurrent test runs never see it and a crash cannot leave it installed; for discovery the two are the same
(a ``.dist-info`` with ``entry_points.txt`` on ``sys.path``).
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
BLOCK = re.compile(r"<!-- (?P<kind>file|example): (?P<path>\S+) -->\s*\n```\w*\n(?P<body>.*?)\n```", re.S)
KINDS = ("model", "renderer", "env", "cost")


def guide_files(kind: str = "file") -> dict[str, str]:
    """The guide's code blocks of one kind (``file``: the sled package; ``example``: the Gymnasium example)."""
    return {m["path"]: m["body"] + "\n" for m in BLOCK.finditer(GUIDE.read_text()) if m["kind"] == kind}


def test_the_guide_contains_a_whole_package_with_every_kind() -> None:
    assert set(guide_files()) == {
        "pyproject.toml", "tests/test_contract.py",
        *(f"lvspc_sled/{m}.py" for m in ("model", "render", "env", "cost", "plugin")),
    }
    hooks = re.findall(r"^def (lvspc_register_\w+)\(", guide_files()["lvspc_sled/plugin.py"], re.M)
    assert hooks == [f"lvspc_register_{kind}s" for kind in KINDS]


@pytest.mark.slow
def test_pip_installed_guide_plugin_is_discovered_checked_run_and_tested(tmp_path: Path) -> None:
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
    # `lvspc plugins --json`, `lvspc check sled sled_track`, then a smoke run (smaller still), in one interpreter
    run = ["run", "--model", "sled", "--env", "sled_track", "--preset", "smoke", "--device", "cpu", "--no-progress",
           "--episodes", "1", "--set", "max_steps=8", "--set", "eval_tasks=1", "--set", "eval_every=1",
           "--set", "sysid.window=4", "--set", f"cache_dir={tmp_path / 'cache'}", "--out", str(tmp_path / "run")]
    script = (
        "import sys; from lvspc_core.cli import main; a = main(['plugins', '--json']); print('=' * 8); "
        f"b = a or main(['check', 'sled', 'sled_track']); print('=' * 8); sys.exit(b or main({run!r}))"
    )
    cli = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert cli.returncode == 0, cli.stdout[-4000:] + cli.stderr[-4000:]
    listing, checked, _ = cli.stdout.split("=" * 8 + "\n")
    mine = {c["kind"]: c for c in json.loads(listing)["components"] if c["distribution"] == "lvspc-sled"}
    assert sorted(mine) == sorted(KINDS)
    assert {(c["version"], c["plugin"]) for c in mine.values()} == {("0.1.0", "sled")}
    passed = [line for line in checked.splitlines() if line.startswith("PASS")]
    assert not [line for line in checked.splitlines() if line.startswith("FAIL")]
    assert len(passed) == sum(len(checks_for(kind)) for kind in KINDS) + 2  # + the env's renderer, the pairing
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert (summary["model"], summary["env"], summary["episodes"]) == ("sled", "sled_track", 1)
    assert [e["episode"] for e in summary["evaluations"]] == [0, 1]

    tests = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(package), str(package / "tests")],
        capture_output=True, text=True, env=env, timeout=300, cwd=package,
    )
    assert tests.returncode == 0, tests.stdout + tests.stderr
    expected = sum(len(checks_for(kind)) for kind in KINDS) + 3  # every check of the four, + the plugin's 3 tests
    assert f"{expected} passed" in tests.stdout
