"""``lvspc diagnose regional_sigma``: σᶻ per entry inside a box of the state space against outside.

The measurement (:func:`contrast`) is checked against NumPy's median and SciPy's Mann–Whitney U; the run-folder
path on a tiny finished toy run, against gpytorch's own predictive variance at the states it reports.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import mannwhitneyu

from _toy_run import toy_config, toy_registry
from lvspc_core.cli import main
from lvspc_core.diagnostics import regional_sigma
from lvspc_core.diagnostics._load import FinishedRun, load_run
from lvspc_core.harness import runner

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> FinishedRun:
    """A finished 3-episode `full` toy run (it fits a GP)."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("regional")
    runner.run(toy_config(root / "cache", variant="full"), root / "run", toy_registry(), progress=False)
    return load_run(root / "run", toy_registry())


def test_contrast_is_the_medians_and_the_mann_whitney_auc() -> None:
    rng = np.random.default_rng(5)
    inside, outside = rng.lognormal(0.5, 0.4, 50).round(1), rng.lognormal(0.0, 0.4, 70).round(1)  # rounded: ties
    c = regional_sigma.contrast(inside, outside)
    assert (c.inside_median, c.outside_median) == (np.median(inside), np.median(outside))
    assert c.ratio == pytest.approx(np.median(inside) / np.median(outside))
    u = mannwhitneyu(inside, outside, alternative="two-sided").statistic
    assert c.auc == pytest.approx(u / (inside.size * outside.size), abs=1e-12)
    with pytest.raises(ValueError, match=r"need states inside and outside the region \(got 0 inside, 70 outside\)"):
        regional_sigma.contrast(np.array([]), outside)


def test_the_priced_norm_is_over_the_entries_the_cost_spec_declares(finished: FinishedRun) -> None:
    """The spec declares ``sigma_entries``; the task cost its factory returns need not carry them."""
    positions = replace(finished, pairing=replace(finished.pairing, cost=replace(finished.pairing.cost, sigma_entries=(0,))))
    rows = regional_sigma.contrasts(positions, _box(finished))
    assert set(rows) == {"x", "v", "‖σᶻ‖ priced (x)"}
    assert rows["‖σᶻ‖ priced (x)"].auc == rows["x"].auc  # the norm of one entry ranks states as that entry does


def test_in_box_needs_every_named_entry_within_its_bounds() -> None:
    z = np.array([[0.5, 0.0], [0.5, 2.0], [1.5, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(regional_sigma.in_box(z, ("x", "v"), {"x": (0.0, 1.0), "v": (-1.0, 1.0)}), [True, False, False, True])
    with pytest.raises(ValueError, match="--box names w, not state entries; the model's state is x, v"):
        regional_sigma.in_box(z, ("x", "v"), {"w": (0.0, 1.0)})


def _box(finished: FinishedRun) -> dict[str, tuple[float, float]]:
    """x above the middle of the positions the run's filter visited (the toy's state is (x, v)), every speed."""
    z, _ = regional_sigma.visited_states(finished.controller(finished.config.seed), finished.data())
    return {"x": (float(z[:, 0].min() + z[:, 0].max()) / 2, 10.0)}


def test_the_run_contrast_is_the_gps_sigma_at_the_filtered_states_of_its_episodes(finished: FinishedRun) -> None:
    controller = finished.controller(finished.config.seed)
    data = finished.data()
    z, u = regional_sigma.visited_states(controller, data)
    assert z.shape == (sum(len(t) for t in data), 2) and u.shape == (z.shape[0], 1)
    observed = np.concatenate([t.mu_y for t in data])
    spread = np.sqrt(np.concatenate([t.var_y for t in data]))
    assert np.all(np.abs(z[:, :1] - observed) < 5.0 * spread + 1e-3)  # the filter follows what it observed
    box = _box(finished)
    rows = regional_sigma.contrasts(finished, box)
    assert set(rows) == {"x", "v", "‖σᶻ‖ priced (x, v)"}  # the toy cost prices every entry
    # The reference: gpytorch's own predictive variance, not the cached path the diagnostic and MPPI use.
    sigma = controller.gp.gpytorch_variance(torch.as_tensor(z), torch.as_tensor(u)).sqrt().numpy()
    inside = z[:, 0] >= box["x"][0]
    assert 0 < inside.sum() < inside.size
    for i, name in enumerate(("x", "v")):
        assert rows[name].inside_median == pytest.approx(np.median(sigma[inside, i]), rel=2e-3)
        assert rows[name].outside_median == pytest.approx(np.median(sigma[~inside, i]), rel=2e-3)
    norm = np.linalg.norm(sigma, axis=-1)
    assert rows["‖σᶻ‖ priced (x, v)"].auc == pytest.approx(regional_sigma.contrast(norm[inside], norm[~inside]).auc, abs=0.02)


def test_the_command_line_prints_one_row_per_measure_and_one_line_for_a_bad_box(
    finished: FinishedRun, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    registry = toy_registry()
    monkeypatch.setattr("lvspc_core.contracts.registry.load_plugins", lambda *args, **kwargs: registry)
    run_dir = str(finished.path)
    assert main(["diagnose", "regional_sigma", run_dir, "--box", f"x={_box(finished)['x'][0]!r},10"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {finished.label} |")]
    assert [row.split("|")[2].strip() for row in rows] == ["x", "v", "‖σᶻ‖ priced (x, v)"]
    assert main(["diagnose", "regional_sigma", run_dir, "--box", "w=0,10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--box names w, not state entries; the model's state is x, v" in err[0]
