"""The trained-ensemble cache: what its key depends on, and concurrent runs training one ensemble once."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core.config import PerceptionSource
from lvspc_core.contracts.safe_io import exclusive_lock
from lvspc_core.harness import runner
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL


def test_the_key_follows_the_model_and_renderer_providers_only(tmp_path: Path) -> None:
    pairing = toy_registry().pairing(TOY_MODEL, TOY_ENV)
    config = toy_config(tmp_path)
    key = runner.perception_key(pairing, config.perception, config.perception_seed)
    others = dataclasses.replace(pairing, providers={**pairing.providers, "env": "lvspc-other 9.9", "cost": "lvspc-other 9.9"})
    assert runner.perception_key(others, config.perception, config.perception_seed) == key  # an env or cost release keeps the ensemble
    for component in ("model", "renderer"):
        newer = dataclasses.replace(pairing, providers={**pairing.providers, component: "lvspc-toy 0.1 (entry point 'toy')"})
        assert runner.perception_key(newer, config.perception, config.perception_seed) != key, component
    assert runner.perception_key(pairing, config.perception, 1) != key


def test_concurrent_runs_with_one_key_collect_and_train_it_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.set_num_threads(1)
    pairing = toy_registry().pairing(TOY_MODEL, TOY_ENV)
    config = toy_config(tmp_path)
    collected: list[str] = []
    original = runner.collect_dataset
    first_collecting, second_waiting = threading.Event(), threading.Event()

    def held_collect(*args, **kwargs):
        collected.append(threading.current_thread().name)
        first_collecting.set()
        second_waiting.wait(timeout=30)  # hold the lock until the second run has found it held: no race on load
        return original(*args, **kwargs)

    monkeypatch.setattr(runner, "collect_dataset", held_collect)
    logs: dict[str, list[str]] = {"a": [], "b": []}
    found: dict[str, Path] = {}
    errors: list[BaseException] = []

    def log_to(name: str) -> Callable[[str], None]:
        def log(line: str) -> None:
            logs[name].append(line)
            if "another process is training" in line:
                second_waiting.set()

        return log

    def ensure(name: str) -> None:
        try:
            found[name] = runner.ensure_perception(pairing, PerceptionSource.of(config), torch.device("cpu"), False, log_to(name))
        except BaseException as exc:  # surfaced below, in the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=ensure, args=(name,), name=name) for name in ("a", "b")]
    threads[0].start()
    assert first_collecting.wait(timeout=60), "the first run never started collecting"
    threads[1].start()
    for t in threads:
        t.join(timeout=300)
    assert errors == []
    assert collected == ["a"]
    assert found["a"] == found["b"] and found["a"].exists()
    assert any("another process is training" in line for line in logs["b"])
    assert any("reusing" in line for line in logs["b"])


def test_a_trained_entry_is_reused_while_another_process_holds_its_lock(tmp_path: Path) -> None:
    """Reuse needs no lock: a sweep worker never waits behind another one that is only reading the entry."""
    torch.set_num_threads(1)
    pairing = toy_registry().pairing(TOY_MODEL, TOY_ENV)
    config = toy_config(tmp_path)
    first = runner.ensure_perception(pairing, PerceptionSource.of(config), torch.device("cpu"), False, lambda line: None)
    folder = next(p for p in first.parents if (p / "ready.json").exists())
    with exclusive_lock(folder / "training.lock"):
        logs: list[str] = []
        result: list[Path] = []
        source = PerceptionSource.of(config)
        worker = threading.Thread(target=lambda: result.append(runner.ensure_perception(pairing, source, torch.device("cpu"), False, logs.append)))
        worker.start()
        worker.join(timeout=60)
        assert not worker.is_alive(), "reuse waited for the training lock"
    assert result == [first] and logs == [f"perception: reusing {first}"]


def test_the_code_in_the_key_is_the_toy_plugins_module_through_partials_and_skips_modules_without_files() -> None:
    import functools

    from lvspc_core.perception.cache import data_modules, source_digest

    pairing = toy_registry().pairing(TOY_MODEL, TOY_ENV)
    wrapped = dataclasses.replace(pairing.model, sample_states=functools.partial(pairing.model.sample_states))
    assert data_modules(pairing) == ["lvspc_core.testing.toys"]
    assert data_modules(dataclasses.replace(pairing, model=wrapped)) == ["lvspc_core.testing.toys"]
    assert source_digest(["builtins", "no_such_package"]) == source_digest([])  # no file to read
