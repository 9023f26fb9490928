"""`filter.online_gp = False` keeps the GP out of the online filter but still hands it to MPPI."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core import runner


@pytest.mark.parametrize("online_gp", [True, False])
def test_online_gp_switch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, online_gp: bool) -> None:
    torch.set_num_threads(1)
    seen: dict[str, list[Any]] = {"filter": [], "mppi": []}
    gpukf, mppi = runner.GPUKF, runner.MPPI

    def filter_spy(*args: Any, transition: Any = None, **kwargs: Any) -> Any:
        seen["filter"].append(transition)
        return gpukf(*args, transition=transition, **kwargs)

    def mppi_spy(*args: Any, transition: Any = None, **kwargs: Any) -> Any:
        seen["mppi"].append(transition)
        return mppi(*args, transition=transition, **kwargs)

    monkeypatch.setattr(runner, "GPUKF", filter_spy)
    monkeypatch.setattr(runner, "MPPI", mppi_spy)
    config = toy_config(tmp_path / "cache", episodes=2, eval_tasks=1, **{"filter.online_gp": online_gp})
    runner.run(config, tmp_path / "run", toy_registry(), progress=False)

    assert seen["mppi"][0] is None and seen["mppi"][-1] is not None  # a GP exists after the first episode
    if online_gp:
        assert [t is None for t in seen["filter"]] == [t is None for t in seen["mppi"]]
    else:
        assert all(t is None for t in seen["filter"])
