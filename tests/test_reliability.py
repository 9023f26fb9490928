"""Reliability: nothing lvspc loads runs code, nothing poisoned is trained or kept, every failure is one line.

Each test is one case of docs/reliability.md. CLI cases go through ``main(argv)`` on the toy plugin (its
registry patched in), so they check the exit status and the exact line a user sees.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from _toy_run import TOY_RUN, read_lines, toy_config, toy_registry
from lvspc_core import cli
from lvspc_core.perception import training
from lvspc_core.perception.data import DatasetError, collect_dataset
from lvspc_core.runner import RunError, ensure_perception, run
from lvspc_core.safe_io import ArtifactError


class Exploit:
    """Unpickling this touches ``marker``: proof that a load executed code."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.touch, (Path(self.marker),))


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache holding the toy ensemble, trained once for the module (tests copy it before tampering)."""
    torch.set_num_threads(1)
    cache = tmp_path_factory.mktemp("cache")
    run(toy_config(cache, episodes=1, eval_tasks=1), tmp_path_factory.mktemp("first") / "run", toy_registry(), progress=False)
    return cache


@pytest.fixture
def own_cache(cache: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "cache"
    shutil.copytree(cache, copy)
    return copy


@pytest.fixture(autouse=True)
def toy_cli(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli, "_registry", lambda strict=False: toy_registry())


def entry(cache: Path) -> Path:
    return next((cache / "perception").glob("*/ready.json")).parent


def toy_args(cache: Path, out: Path, **extra: Any) -> list[str]:
    values = {**{k: v for k, v in TOY_RUN.items() if k not in ("model", "env")}, "cache_dir": str(cache), "episodes": 1,
              "eval_tasks": 1, **extra}
    sets = [f"--set={k}={json.dumps(v)}" for k, v in values.items()]
    return ["--model", TOY_RUN["model"], "--env", TOY_RUN["env"], "--preset", "smoke", "--out", str(out), "--no-progress", *sets]


def fails(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str, status: int = 2) -> str:
    """``lvspc argv`` exits ``status`` with ONE stderr line containing every needle, and no traceback."""
    assert cli.main(argv) == status
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------------------ 1. nothing executes


def test_a_pickle_in_the_cache_is_refused_unrun(own_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = entry(own_cache)
    marker = tmp_path / "ran"
    checkpoint = folder / "ensemble.safetensors"
    torch.save({"x": Exploit(marker)}, checkpoint)
    ready = json.loads((folder / "ready.json").read_text())
    from lvspc_core.safe_io import sha256_file

    (folder / "ready.json").write_text(json.dumps({**ready, "sha256": sha256_file(checkpoint)}))  # a consistent forgery
    fails(capsys, ["run", *toy_args(own_cache, tmp_path / "run")], str(checkpoint), "old pickle-based format")
    assert not marker.exists()


def test_ready_json_may_not_leave_its_entry_and_must_match_its_sha256(own_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = entry(own_cache)
    ready = json.loads((folder / "ready.json").read_text())
    (folder / "ready.json").write_text(json.dumps({**ready, "checkpoint": "../../elsewhere.pt"}))
    fails(capsys, ["run", *toy_args(own_cache, tmp_path / "a")], "points outside it")
    (folder / "ready.json").write_text(json.dumps({**ready, "sha256": "0" * 64}))
    fails(capsys, ["run", *toy_args(own_cache, tmp_path / "b")], "does not match the sha256", f"delete {folder}")
    (folder / "ready.json").write_text(json.dumps({"checkpoint": "ensemble.pt"}))  # an entry of an older lvspc
    fails(capsys, ["run", *toy_args(own_cache, tmp_path / "c")], "older lvspc", f"delete {folder}")


def test_a_pickled_state_or_checkpoint_given_on_the_command_line_is_refused_unrun(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "ran"
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out)]) == 0
    capsys.readouterr()
    (out / "state.safetensors").write_bytes(pickle.dumps({"x": Exploit(marker)}))
    fails(capsys, ["run", "--resume", str(out), "--no-progress"], "state.safetensors", "old pickle-based format", "another --out")
    (out / "state.safetensors").unlink()
    torch.save({"x": Exploit(marker)}, out / "state.pt")  # a run directory of an older lvspc
    fails(capsys, ["run", "--resume", str(out), "--no-progress"], "state.pt", "old pickle-based format")
    given = tmp_path / "given.pt"
    torch.save({"x": Exploit(marker)}, given)
    fails(capsys, ["run", *toy_args(cache, tmp_path / "other", perception_checkpoint=str(given))], str(given), "old pickle-based")
    assert not marker.exists()


# ------------------------------------------------------------------------------ 2. nothing poisoned is kept


def test_a_nan_poisoned_chunk_is_refused_by_name_and_nothing_is_marked_ready(tmp_path: Path) -> None:
    config = toy_config(tmp_path / "cache")
    registry = toy_registry()
    pairing = registry.pairing(config.model, config.env)
    from lvspc_core.runner import perception_key

    folder = tmp_path / "cache" / "perception" / f"{pairing.model.name}-{pairing.renderer.name}-{perception_key(pairing, config)}"
    data = collect_dataset(pairing.model, pairing.renderer, config.perception, folder / "data", config.perception_seed, progress=False)
    chunk = sorted(data.glob("chunk-*.npz"))[0]
    with np.load(chunk, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["labels"][3, 0] = np.nan
    np.savez(chunk, **arrays)
    with pytest.raises(DatasetError, match=rf"{chunk.name}: labels of frame 3 are not finite"):
        ensure_perception(pairing, config, torch.device("cpu"), False, lambda _: None)
    assert not (folder / "ready.json").exists() and not (folder / "ensemble.safetensors").exists()


def test_a_renderer_giving_nan_pixels_stops_collection_naming_chunk_and_frame(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    renderer = pairing.renderer.factory()
    clean = renderer.render

    def poisoned(states: np.ndarray, appearance: Any) -> np.ndarray:
        images = np.array(clean(states, appearance), dtype=np.float32)
        images[2] = np.nan
        return images

    monkeypatch.setattr(renderer, "render", poisoned)
    spec = dataclasses.replace(pairing.renderer, factory=lambda: renderer)
    with pytest.raises(DatasetError, match="chunk 0: the renderer gave non-finite pixels for frame 2"):
        collect_dataset(pairing.model, spec, config.perception, tmp_path / "data", 0, progress=False)
    assert not list((tmp_path / "data").glob("chunk-*.npz"))


def test_a_non_finite_loss_stops_training_and_saves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    data = collect_dataset(pairing.model, pairing.renderer, config.perception, tmp_path / "data", 0, progress=False)
    monkeypatch.setattr(training.Trainer, "step", lambda self, images, targets: float("nan"))
    with pytest.raises(training.TrainingError, match="training loss of batch 1 is nan at epoch 1; nothing was saved"):
        training.train_ensemble(data, pairing.model, pairing.renderer.image_spec, config.perception, tmp_path / "t", 0, torch.device("cpu"), progress=False)
    assert not (tmp_path / "t" / training.CHECKPOINT).exists()


def test_an_ensemble_non_finite_on_the_first_image_stops_the_run(cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lvspc_core.perception.ensemble import Ensemble

    monkeypatch.setattr(Ensemble, "predict", lambda self, images: (torch.full((1, 1), float("nan")), torch.ones(1, 1)))
    with pytest.raises(RunError, match="gives non-finite output .* on the environment's first image; retrain it"):
        run(toy_config(cache, episodes=1, eval_tasks=1), tmp_path / "run", toy_registry(), progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists() and not (tmp_path / "run" / "summary.json").exists()


# ------------------------------------------------------------------------------ 3. one clear line per failure


def test_truncated_and_garbled_files_are_one_line_each(cache: Path, own_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = entry(own_cache)
    checkpoint = folder / "ensemble.safetensors"
    given = tmp_path / "cut.safetensors"
    given.write_bytes(checkpoint.read_bytes()[:1000])
    fails(capsys, ["run", *toy_args(cache, tmp_path / "a", perception_checkpoint=str(given))], str(given), "truncated or corrupt")
    given.write_bytes(os.urandom(5000))
    fails(capsys, ["run", *toy_args(cache, tmp_path / "b", perception_checkpoint=str(given))], str(given), "truncated or corrupt")

    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out)]) == 0
    capsys.readouterr()
    state = out / "state.safetensors"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    fails(capsys, ["run", "--resume", str(out), "--no-progress"], str(state), "truncated or corrupt", "another --out")

    (out / "summary.json").write_text('{"episodes": 1, "evalu')
    fails(capsys, ["report", str(out), "--no-video"], str(out / "summary.json"), "not valid JSON")

    data = next(folder.glob("data"))
    chunk = sorted(data.glob("chunk-*.npz"))[0]
    chunk.write_bytes(chunk.read_bytes()[:200])
    fails(capsys, ["train", *toy_args(cache, tmp_path / "t"), "--data", str(data)], str(chunk), "missing or corrupt", "lvspc collect")


def test_unwritable_out_and_cache_are_one_line(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")  # a path under a file cannot be created, for root as for anyone (unlike chmod)
    fails(capsys, ["run", *toy_args(cache, blocker / "run")], str(blocker), "writable")
    fails(capsys, ["run", *toy_args(blocker / "cache", tmp_path / "run")], str(blocker), "writable")


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_cuda_is_one_line(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fails(capsys, ["run", *toy_args(cache, tmp_path / "run", device="cuda")], "no CUDA device", "--device cpu")


def test_debug_shows_the_traceback(cache: Path, tmp_path: Path) -> None:
    given = tmp_path / "junk.safetensors"
    given.write_bytes(b"junk")
    with pytest.raises(ArtifactError, match="truncated or corrupt"):
        cli.main(["run", "--debug", *toy_args(cache, tmp_path / "r", perception_checkpoint=str(given))])


def test_a_closed_stdout_is_no_traceback() -> None:
    """``lvspc plugins --json | head``: the reader went away before lvspc wrote a byte."""
    proc = subprocess.Popen([sys.executable, "-m", "lvspc_core.cli", "plugins", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()


# ------------------------------------------------------------------------------ 5. no silent drops


def test_resume_refuses_changed_options_and_extends_with_more_episodes(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out, episodes=2, eval_every=2)]) == 0
    capsys.readouterr()
    before = (out / "metrics.jsonl").read_bytes()
    fails(capsys, ["run", "--resume", str(out), "--episodes", "3", "--set", "mppi.samples=5"], "mppi.samples=32 (asked: 5)", "another --out")
    assert (out / "metrics.jsonl").read_bytes() == before
    assert cli.main(["run", "--resume", str(out), "--episodes", "4", "--set", "device=\"cpu\"", "--no-progress"]) == 0
    capsys.readouterr()
    assert [m["episode"] for m in read_lines(out / "metrics.jsonl")] == [1, 2, 3, 4]
    assert (out / "metrics.jsonl").read_bytes().startswith(before)  # the first two episodes are kept as they were
    assert [e["episode"] for e in read_lines(out / "evaluations.jsonl")] == [0, 2, 4]  # eval_every=2 goes on
    assert json.loads((out / "config.json").read_text())["episodes"] == 4
    fails(capsys, ["run", "--resume", str(out), "--episodes", "3"], "--episodes must be at least 4")


def test_out_of_range_record_episodes_and_string_numbers_are_errors(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fails(capsys, ["run", *toy_args(cache, tmp_path / "a", episodes=2, record_episodes=[99])], "record_episodes [99]", "1..2")
    toml = tmp_path / "c.toml"
    toml.write_text('episodes = "3"\n[perception]\nconv_channels = [4, 4, 8, 8]\n')
    fails(capsys, ["run", "--config", str(toml), "--out", str(tmp_path / "b")], "episodes = '3'", "valid integer")
    toml.write_text("episodes = 3\n[perception]\nconv_channels = [4, 4, 8, 8]\n")  # lists still give tuples
    from lvspc_core.config import resolve_config

    assert resolve_config(file=toml).perception.conv_channels == (4, 4, 8, 8)


# ------------------------------------------------------------------------------ 6. nothing shared can overwrite a file


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    """A file of the user's that a planted link points to: it must never change."""
    path = tmp_path / "mine" / "precious.txt"
    path.parent.mkdir()
    path.write_text("precious\n")
    return path


def plant_link(path: Path, victim: Path) -> None:
    """Replace ``path`` by a link to ``victim``, which gets ``path``'s content (so reading through it still works)."""
    victim.write_bytes(path.read_bytes() if path.exists() else b"")
    path.unlink(missing_ok=True)
    path.symlink_to(victim)


@pytest.mark.parametrize("name", [".lock", "metrics.jsonl", "config.json"])
def test_a_link_in_a_run_is_refused_by_name_and_its_target_is_unchanged(
    cache: Path, tmp_path: Path, victim: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "runs" / "a"
    assert cli.main(["run", *toy_args(cache, out)]) == 0
    capsys.readouterr()
    plant_link(out / name, victim)
    before = victim.read_bytes()
    fails(capsys, ["run", "--resume", str(out), "--episodes", "3", "--no-progress"], f"{out / name} is a symbolic link")
    assert victim.read_bytes() == before
    assert len(read_lines(out / "metrics.jsonl")) == 1  # nothing ran


@pytest.mark.parametrize("name", ["training.jsonl", "perception.json", "entry.json"])
def test_a_link_in_a_cache_entry_is_refused_by_name_and_its_target_is_unchanged(
    own_cache: Path, tmp_path: Path, victim: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = entry(own_cache)
    (folder / "ready.json").unlink()  # an entry still to train (or retrain)
    if name == "entry.json":
        (folder / name).unlink()
    plant_link(folder / name, victim)
    before = victim.read_bytes()
    fails(capsys, ["run", *toy_args(own_cache, tmp_path / "run")], f"{folder / name} is a symbolic link")
    assert victim.read_bytes() == before and not (folder / "ready.json").exists()


def test_a_link_where_a_temporary_file_used_to_go_is_never_touched(own_cache: Path, tmp_path: Path, victim: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = entry(own_cache)
    (folder / "ready.json").unlink()
    (folder / "perception.json.tmp").symlink_to(victim)  # the fixed temporary name of an older lvspc
    assert cli.main(["run", *toy_args(own_cache, tmp_path / "run")]) == 0
    capsys.readouterr()
    assert victim.read_text() == "precious\n" and (folder / "ready.json").is_file()


def test_out_over_a_folder_lvspc_did_not_make_is_refused_and_its_files_kept(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "config.json").write_text('{"mine": 1}\n')
    (proj / "summary.json").write_text('{"mine": 2}\n')
    fails(capsys, ["run", *toy_args(cache, proj)], f"{proj} is not empty and was not made by lvspc", "another --out")
    fails(capsys, ["train", *toy_args(cache, proj)], f"{proj} is not empty and was not made by lvspc")
    assert sorted(p.name for p in proj.iterdir()) == ["config.json", "summary.json"]
    assert (proj / "config.json").read_text() == '{"mine": 1}\n' and (proj / "summary.json").read_text() == '{"mine": 2}\n'


def test_a_run_made_before_the_marker_is_recognised_by_its_state_and_resumes(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out)]) == 0
    (out / ".lvspc").unlink()
    assert cli.main(["run", "--resume", str(out), "--episodes", "2", "--no-progress"]) == 0
    capsys.readouterr()
    assert [m["episode"] for m in read_lines(out / "metrics.jsonl")] == [1, 2] and (out / ".lvspc").is_file()


def test_train_out_replaces_an_ensemble_only_with_force(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "perception"
    assert cli.main(["train", *toy_args(cache, out)]) == 0
    checkpoint = out / training.CHECKPOINT
    first = checkpoint.stat().st_ino
    fails(capsys, ["train", *toy_args(cache, out)], f"{checkpoint} exists", "--force")
    assert checkpoint.stat().st_ino == first
    assert cli.main(["train", *toy_args(cache, out), "--force"]) == 0
    assert checkpoint.stat().st_ino != first  # a new file, renamed onto the old one


def test_an_edited_renderer_changes_the_cache_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lvspc_core.runner import perception_key

    package = tmp_path / "src" / "edited_renderer"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    draw = package / "draw.py"
    draw.write_text("from lvspc_core.testing.toys import ToyDotRenderer\n\n\nclass Renderer(ToyDotRenderer):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    edited = dataclasses.replace(pairing, renderer=dataclasses.replace(pairing.renderer, factory="edited_renderer.draw:Renderer"))
    key = perception_key(edited, config)
    assert key != perception_key(pairing, config)
    original = draw.read_text()
    draw.write_text(original.replace("pass", "scale = 2.0"))  # same version, new code
    assert perception_key(edited, config) != key
    draw.write_text(original)
    assert perception_key(edited, config) == key  # the content counts, not the time it was written
    (package / "__pycache__").mkdir()
    (package / "__pycache__" / "draw.cpython-311.pyc").write_bytes(b"bytecode")
    assert perception_key(edited, config) == key
    (package / "scene.xml").write_text("<mujoco/>")  # a data file the renderer may load
    assert perception_key(edited, config) != key


def test_cache_list_and_clear(own_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from lvspc_core.safe_io import exclusive_lock

    ready = entry(own_cache)
    key = ready.name.rsplit("-", 1)[1]
    pending = ready.with_name(ready.name[: -len(key)] + "0123456789abcdef")
    shutil.copytree(ready, pending)
    (pending / "ready.json").unlink()
    (pending / "entry.json").unlink()  # as an entry of an older lvspc: its name still gives key and model
    monkeypatch.setenv("LVSPC_CACHE", str(own_cache))
    assert cli.main(["cache", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["KEY", "MODEL", "ENV", "SIZE", "STATE", "CREATED"] and len(lines) == 3
    rows = {line.split()[0]: line.split() for line in lines[1:]}
    env = toy_registry().env(TOY_RUN["env"]).id
    size = sum(p.stat().st_size for p in ready.rglob("*") if p.is_file())
    assert rows[key][1:3] == [TOY_RUN["model"], env] and rows[key][5] == "ready"
    assert " ".join(rows[key][3:5]) == cli._size(size)
    assert rows["0123456789abcdef"][1:3] == [TOY_RUN["model"], "?"] and rows["0123456789abcdef"][5:7] == ["not", "ready"]

    fails(capsys, ["cache", "clear", "feedface"], "no cache entry 'feedface'", "lvspc cache list")
    assert cli.main(["cache", "clear", key]) == 0
    assert capsys.readouterr().out.startswith(f"removed {ready} (") and not ready.exists() and pending.exists()
    with exclusive_lock(pending / "training.lock"):  # another process training it
        assert cli.main(["cache", "clear"]) == 1
        assert "kept" in capsys.readouterr().err and pending.exists()
    assert cli.main(["cache", "clear", "--cache-dir", str(own_cache)]) == 0
    assert capsys.readouterr().out.startswith(f"removed {pending} (") and not pending.exists()
    assert cli.main(["cache", "list"]) == 0
    assert "(no entries" in capsys.readouterr().out
