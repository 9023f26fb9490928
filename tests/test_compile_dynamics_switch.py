"""`compile_dynamics` routes every use of the dynamics (filter, MPPI, GP fit) through `SymbolicDynamics.fused`."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core.harness import runner
from lvspc_core.symbolic import SymbolicDynamics


@pytest.mark.parametrize("compile_dynamics", [False, True])
def test_compile_dynamics_switch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compile_dynamics: bool) -> None:
    torch.set_num_threads(1)
    calls = {"eager": 0, "fused": 0}
    eager = SymbolicDynamics.__call__

    def counting_eager(self, z, u, rho):
        calls["eager"] += 1
        return eager(self, z, u, rho)

    def fused(self):  # stands in for torch.compile, which is tested in test_symbolic.py
        def call(z, u, rho):
            calls["fused"] += 1
            return eager(self, z, u, rho)

        return call

    # Offline data collection rolls the model out eagerly; train (and cache) the ensemble before counting.
    runner.run(toy_config(tmp_path / "cache", episodes=1, eval_tasks=1), tmp_path / "warm", toy_registry(), progress=False)
    monkeypatch.setattr(SymbolicDynamics, "__call__", counting_eager)
    monkeypatch.setattr(SymbolicDynamics, "fused", property(fused))
    config = toy_config(tmp_path / "cache", episodes=2, eval_tasks=1, compile_dynamics=compile_dynamics)
    runner.run(config, tmp_path / "run", toy_registry(), progress=False)

    used, unused = ("fused", "eager") if compile_dynamics else ("eager", "fused")
    assert calls[used] > 0
    assert calls[unused] == 0
