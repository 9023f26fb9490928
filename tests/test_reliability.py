"""Reliability: nothing lvspc loads runs code, nothing poisoned is trained or kept, every failure is one line.

Each test is one case of docs/reliability.md. CLI cases go through ``main(argv)`` on the toy plugin (its
registry patched in), so they check the exit status and the exact line a user sees.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import re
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
from lvspc_core.config import PerceptionSource
from lvspc_core.contracts.safe_io import ArtifactError
from lvspc_core.harness.runner import RunError, ensure_perception, run
from lvspc_core.perception import training
from lvspc_core.perception.data import DatasetError, collect_dataset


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


#: The most characters of the one line the input errors of docs/reliability.md print (paths aside).
SHORT = 200


def fails(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str, status: int = 2, short: bool = False) -> str:
    """``lvspc argv`` exits ``status`` with ONE stderr line containing every needle, and no traceback (with
    ``short``: at most :data:`SHORT` characters once each absolute path counts as one word)."""
    assert cli.main(argv) == status
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not short or len(re.sub(r"/[^\s;,)]+", "PATH", lines[0])) <= SHORT, lines[0]
    return lines[0]


# ------------------------------------------------------------------------------ 1. nothing executes


def test_a_pickle_in_the_cache_is_refused_unrun(own_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = entry(own_cache)
    marker = tmp_path / "ran"
    checkpoint = folder / "ensemble.safetensors"
    torch.save({"x": Exploit(marker)}, checkpoint)
    ready = json.loads((folder / "ready.json").read_text())
    from lvspc_core.contracts.safe_io import sha256_file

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
    from lvspc_core.harness.runner import perception_key

    key = perception_key(pairing, config.perception, config.perception_seed)
    folder = tmp_path / "cache" / "perception" / f"{pairing.model.name}-{pairing.renderer.name}-{key}"
    data = collect_dataset(pairing.model, pairing.renderer, config.perception, folder / "data", config.perception_seed, progress=False)
    chunk = sorted(data.glob("chunk-*.npz"))[0]
    with np.load(chunk, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["labels"][3, 0] = np.nan
    np.savez(chunk, **arrays)
    with pytest.raises(DatasetError, match=rf"{chunk.name}: labels of frame 3 are not finite"):
        ensure_perception(pairing, PerceptionSource.of(config), torch.device("cpu"), False, lambda _: None)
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


# ------------------------------------------------------------------------------ 6. values, not only finiteness


def _poison_first_chunk(tmp_path: Path, value: float) -> tuple[Any, Any, Path, Path]:
    """A cache entry's data with one label of the first chunk set to ``value``: (config, pairing, entry, chunk)."""
    from lvspc_core.harness.runner import perception_key

    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    key = perception_key(pairing, config.perception, config.perception_seed)
    folder = tmp_path / "cache" / "perception" / f"{pairing.model.name}-{pairing.renderer.name}-{key}"
    data = collect_dataset(pairing.model, pairing.renderer, config.perception, folder / "data", config.perception_seed, progress=False)
    chunk = sorted(data.glob("chunk-*.npz"))[0]
    with np.load(chunk, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["labels"][5, 0] = value
    np.savez(chunk, **arrays)
    return config, pairing, folder, chunk


@pytest.mark.parametrize("value", [1e12, -1e12, 1e38, 40.0])
def test_a_finite_but_absurd_label_is_refused_and_nothing_is_marked_ready(tmp_path: Path, value: float) -> None:
    config, pairing, folder, chunk = _poison_first_chunk(tmp_path, value)
    stored = re.escape(f"{np.float32(value):.4g}")  # labels are float32
    with pytest.raises(DatasetError, match=rf"{chunk.name}: label 0 of frame 5 is {stored}, outside the model's range -4.797..4.797"):
        ensure_perception(pairing, PerceptionSource.of(config), torch.device("cpu"), False, lambda _: None)
    assert not (folder / "ready.json").exists() and not (folder / "ensemble.safetensors").exists()


def test_the_label_range_holds_every_collected_label(tmp_path: Path) -> None:
    """The range is the model's (its sample_states, widened), never tighter than what collection produces."""
    from lvspc_core.perception.data import Dataset, observation_range

    config = toy_config(tmp_path / "cache", **{"perception.trajectories": 200})
    pairing = toy_registry().pairing(config.model, config.env)
    data = Dataset(collect_dataset(pairing.model, pairing.renderer, config.perception, tmp_path / "data", 0, progress=False))
    labels = np.concatenate([data.read(i, ("labels",))["labels"] for i in range(len(data.chunk_files))])
    lo, hi = observation_range(pairing.model)
    np.testing.assert_allclose([lo[0], hi[0]], [-4.8, 4.8], atol=0.01)  # toy x in ±1.6, one width (3.2) each side
    assert lo[0] < labels.min() and labels.max() < hi[0]


def test_an_exploding_validation_nll_stops_training_and_saves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    data = collect_dataset(pairing.model, pairing.renderer, config.perception, tmp_path / "data", 0, progress=False)
    real = training.evaluate
    monkeypatch.setattr(training, "evaluate", lambda *a: dataclasses.replace(real(*a), member_nll=2e4))
    with pytest.raises(training.TrainingError, match=r"validation NLL is 2e\+04 at epoch 1 \(diverged\); nothing was saved"):
        training.train_ensemble(data, pairing.model, pairing.renderer.image_spec, config.perception, tmp_path / "t", 0, torch.device("cpu"), progress=False)
    assert not (tmp_path / "t" / training.CHECKPOINT).exists()


@pytest.mark.parametrize("key,value", [("filter.kappa", "NaN"), ("gp.lr", "Infinity"), ("mppi.noise_std", "-Infinity"), ("beta_max", "NaN")])
def test_non_finite_config_floats_are_refused(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str, value: str) -> None:
    fails(capsys, ["run", *toy_args(cache, tmp_path / "run"), "--set", f"{key}={value}"], f"{key} = ", "finite number", short=True)
    assert not (tmp_path / "run").exists()


def _tamper_state(out: Path, **controller: Any) -> None:
    from lvspc_core.contracts.safe_io import load_tree, save_tree

    state = load_tree(out / "state.safetensors", "")
    state["controller"].update(controller)
    save_tree(out / "state.safetensors", state)


@pytest.mark.parametrize(
    "rho,needle",
    [([float("nan"), 0.1], "is not finite or outside the bounds"), ([100.0, 0.1], "is not finite or outside the bounds"),
     ([1.0], "has shape (1,)")],
)
def test_a_poisoned_resumed_state_is_refused_before_the_first_episode(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, rho: list[float], needle: str
) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out)]) == 0
    capsys.readouterr()
    _tamper_state(out, rho=np.array(rho))
    before = [(out / name).read_bytes() for name in ("metrics.jsonl", "config.json")]
    from lvspc_core import algorithm

    def no_episode(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an episode ran on a poisoned state")

    monkeypatch.setattr(algorithm.Controller, "episode", no_episode)
    fails(capsys, ["run", "--resume", str(out), "--episodes", "2", "--no-progress"], "state.safetensors", needle, "another --out", short=True)
    assert [(out / name).read_bytes() for name in ("metrics.jsonl", "config.json")] == before  # still a 1-episode run


# ------------------------------------------------------------------------------ 7. plugin collisions are loud


def _two_toys(monkeypatch: pytest.MonkeyPatch, prefer: str | None = None) -> None:
    """The toy components from two distributions (an impostor installed beside the real one)."""
    from lvspc_core.contracts.registry import Provider, load_plugins
    from lvspc_core.testing.toys import ToyPlugin

    if prefer is not None:
        monkeypatch.setenv("LVSPC_PREFER", prefer)
    plugins = [(ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy")), (ToyPlugin(), Provider("toy", "impostor", "9.9", "toy"))]
    registry = load_plugins(strict=False, entry_points=[], extra=plugins)
    monkeypatch.setattr(cli, "_registry", lambda strict=False: registry)


@pytest.mark.parametrize("command", [["check", "toy_integrator"], ["check", "--all"], ["collect"], ["run"]])
def test_a_name_two_distributions_provide_is_refused_naming_both(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, command: list[str]
) -> None:
    _two_toys(monkeypatch)
    argv = command if command[0] == "check" else [*command, *toy_args(cache, tmp_path / "out")]
    fails(capsys, argv, "is provided by both lvspc-toy 0.0 and impostor 9.9", "LVSPC_PREFER=", short=True)
    assert not (tmp_path / "out").exists()


def test_a_chosen_distribution_is_used_and_recorded(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    names = ["toy_integrator", "toy_dot", "toy_track-v0", "toy_track-v0/toy_integrator"]
    _two_toys(monkeypatch, prefer=",".join(f"{n}=lvspc-toy" for n in names))
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out)]) == 0, capsys.readouterr().err
    providers = json.loads((out / "plugins.json").read_text())["providers"]
    assert all(p.startswith("lvspc-toy 0.0") for p in providers.values()), providers


# ------------------------------------------------------------------------------ 8. records are checked


def test_a_damaged_record_line_is_named_and_the_state_rebuilds_it(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out, episodes=3, eval_every=3)]) == 0
    capsys.readouterr()
    metrics = out / "metrics.jsonl"
    clean = metrics.read_bytes()
    lines = clean.decode().splitlines(keepends=True)
    metrics.write_text(lines[0] + '{"episode": 2, "succ\n' + lines[2])
    fails(capsys, ["report", str(out), "--no-video"], f"{metrics}, line 2: not valid JSON", "--resume", short=True)
    # The episode count comes from the state, not from the damaged copy (which holds 1 readable line).
    fails(capsys, ["run", "--resume", str(out), "--episodes", "2", "--no-progress"], "has 3 episodes already")
    assert json.loads((out / "config.json").read_text())["episodes"] == 3
    assert cli.main(["run", "--resume", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert metrics.read_bytes() == clean  # rebuilt from the state, byte for byte
    assert cli.main(["report", str(out), "--no-video"]) == 0


@pytest.mark.parametrize("record", [[1], [1, 2]])
def test_resume_refuses_a_record_episodes_change_for_episodes_already_run(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], record: list[int]
) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", *toy_args(cache, out, episodes=1)]) == 0
    capsys.readouterr()
    config = (out / "config.json").read_bytes()
    argv = ["run", "--resume", str(out), "--episodes", "2", "--set", f"record_episodes={json.dumps(record)}", "--no-progress"]
    fails(capsys, argv, "record_episodes may only add episodes after 1", short=True)
    assert (out / "config.json").read_bytes() == config and not (out / "episodes").exists()
    assert cli.main([*argv[:-3], "--set", "record_episodes=[2]", "--no-progress"]) == 0  # one not yet run may be added
    assert (out / "episodes" / "episode-0002.npz").exists()


# ------------------------------------------------------------------------------ 9. every input error is one line


@pytest.mark.parametrize(
    "command,target",
    [("collect", "lvspc_core.perception.data.make_chunk"), ("train", "lvspc_core.perception.training.Trainer.step"),
     ("run", "lvspc_core.algorithm.Controller.episode")],
)
def test_ctrl_c_is_one_line_and_exit_130(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, command: str, target: str
) -> None:
    def interrupt(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(target, interrupt)
    own = tmp_path / "cache" if command != "run" else cache  # collect and train must not share the trained cache
    fails(capsys, [command, *toy_args(own, tmp_path / "out")], f"lvspc {command}: interrupted; rerun the same command to continue", status=130, short=True)


def test_a_full_disk_names_the_file(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    # the first file a run writes is its folder's marker
    fails(capsys, ["run", *toy_args(cache, tmp_path / "run")], "no space left on the device writing", str(tmp_path / "run" / ".lvspc"), short=True)


def _checkpoint_with(path: Path, change: Any) -> Path:
    from lvspc_core.contracts.safe_io import load_tree, save_tree

    payload = load_tree(path, "")
    change(payload)
    return save_tree(path.parent / "changed.safetensors", payload)


def _set_hidden(payload: dict[str, Any]) -> None:
    payload["architecture"]["hidden"] = 4096  # the weights stored are for 16 units


def _drop_key(payload: dict[str, Any]) -> None:
    payload["members"][1].pop(next(iter(payload["members"][1])))


def _reshape(payload: dict[str, Any]) -> None:
    key = next(iter(payload["members"][0]))
    payload["members"][0][key] = payload["members"][0][key].reshape(-1)


def _negative_channels(payload: dict[str, Any]) -> None:
    payload["architecture"]["conv_channels"] = [-8, 8, 8, 8]


@pytest.mark.parametrize(
    "change,needle",
    [(_set_hidden, "do not match its architecture"), (_drop_key, "member 1's weights do not match"),
     (_reshape, "member 0's weights do not match"), (_negative_channels, "invalid architecture")],
)
def test_a_checkpoint_whose_weights_do_not_fit_its_architecture_is_refused(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], change: Any, needle: str
) -> None:
    given = _checkpoint_with(shutil.copy(entry(cache) / "ensemble.safetensors", tmp_path / "e.safetensors"), change)
    fails(capsys, ["run", *toy_args(cache, tmp_path / "run", perception_checkpoint=str(given))], str(given), needle, short=True)


def test_a_deeply_nested_header_is_refused(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from safetensors.torch import save_file

    given = tmp_path / "deep.safetensors"
    save_file({"t0": torch.zeros(1)}, given, metadata={"lvspc.format": "lvspc-tree/1", "lvspc.tree": "[" * 200_000 + "]" * 200_000})
    fails(capsys, ["run", *toy_args(cache, tmp_path / "run", perception_checkpoint=str(given))], str(given), "nests its structure deeper", short=True)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "argv,needles",
    [
        (["--set", "seed=" + "7" * 5000], ["--set value '77", "(5000 characters) is too long a number"]),
        (["--set", "perception.conv_channels=[-8, 8, 8, 8]"], ["perception.conv_channels.0 = -8", "greater than or equal to 1"]),
        (["--set", "record_episodes=[99]"], ["invalid configuration: record_episodes [99] lie outside the run's episodes 1..1"]),
        (["--config", "LATIN1"], ["is not UTF-8 text", "save it as UTF-8"]),
    ],
)
def test_bad_options_are_one_short_line(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needles: list[str]) -> None:
    argv = [str(_write(tmp_path / "c.toml", "name = 'caf\xe9'\n".encode("latin-1"))) if a == "LATIN1" else a for a in argv]
    line = fails(capsys, ["run", *toy_args(cache, tmp_path / "run"), *argv], *needles, short=True)
    assert "perception" not in line.replace("perception.conv_channels", ""), line  # no configuration dump


@pytest.mark.parametrize("sweep,needle", [("tasks = 5", "tasks is a list of 'model/env' pairs"), ("seeds = 1.5", "seeds = 1.5: give whole numbers")])
def test_bad_sweep_specs_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], sweep: str, needle: str) -> None:
    spec = _write(tmp_path / "s.toml", f"[sweep]\n{sweep}\n".encode())
    fails(capsys, ["sweep", str(spec), "--out", str(tmp_path / "out")], needle, short=True)


@pytest.mark.parametrize("damaged", ["summary.json", "config.json"])
def test_a_sweep_over_a_damaged_run_names_the_file(cache: Path, tmp_path: Path, damaged: str) -> None:
    from _toy_run import toy_sweep_spec
    from lvspc_core.harness.sweep import plan, run_status

    spec = toy_sweep_spec(cache, variants=["no-gp"], seeds="0", run={"episodes": 1})
    [planned] = plan(spec, tmp_path / "sweep", toy_registry())
    run(planned.config, planned.out, toy_registry(), progress=False)
    assert run_status(planned) == "done"
    (planned.out / damaged).write_text('{"episodes": ')
    with pytest.raises(ArtifactError, match=f"{planned.out / damaged} is not valid JSON"):
        run_status(planned)


@pytest.mark.parametrize("given,expected", [(None, "egl"), ("osmesa", "osmesa")])
def test_mujoco_gl_defaults_to_egl_before_any_simulator_import(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], given: str | None, expected: str) -> None:
    if given is None:
        monkeypatch.setenv("MUJOCO_GL", "recorded")  # so that the test's end restores the caller's value
        monkeypatch.delenv("MUJOCO_GL")
    else:
        monkeypatch.setenv("MUJOCO_GL", given)
    assert cli.main(["plugins", "--json"]) == 0
    assert os.environ["MUJOCO_GL"] == expected


# ------------------------------------------------------------------------------ 10. nothing shared can overwrite a file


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
    from lvspc_core.harness.runner import perception_key

    package = tmp_path / "src" / "edited_renderer"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    draw = package / "draw.py"
    draw.write_text("from lvspc_core.testing.toys import ToyDotRenderer\n\n\nclass Renderer(ToyDotRenderer):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    config = toy_config(tmp_path / "cache")
    pairing = toy_registry().pairing(config.model, config.env)
    edited = dataclasses.replace(pairing, renderer=dataclasses.replace(pairing.renderer, factory="edited_renderer.draw:Renderer"))
    key = perception_key(edited, config.perception, config.perception_seed)
    assert key != perception_key(pairing, config.perception, config.perception_seed)
    original = draw.read_text()
    draw.write_text(original.replace("pass", "scale = 2.0"))  # same version, new code
    assert perception_key(edited, config.perception, config.perception_seed) != key
    draw.write_text(original)
    assert perception_key(edited, config.perception, config.perception_seed) == key  # the content counts, not the time it was written
    (package / "__pycache__").mkdir()
    (package / "__pycache__" / "draw.cpython-311.pyc").write_bytes(b"bytecode")
    assert perception_key(edited, config.perception, config.perception_seed) == key
    (package / "scene.xml").write_text("<mujoco/>")  # a data file the renderer may load
    assert perception_key(edited, config.perception, config.perception_seed) != key


def test_cache_list_and_clear(own_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from lvspc_core.contracts.safe_io import exclusive_lock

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
