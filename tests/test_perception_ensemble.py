"""The ensemble networks: grouped form == member loop, moment matching, NLL, checkpoints."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import resolve_config
from lvspc_core.contracts.safe_io import ArtifactError, save_tree
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.perception.ensemble import (
    GROUPED_MAX_BATCH,
    Architecture,
    Ensemble,
    EnsembleMismatchError,
    Member,
    Normaliser,
    combine_gaussians,
    gaussian_nll,
    load_ensemble,
    make_members,
    save_checkpoint,
    split_output,
    stack_members,
    unstack_members,
)
from lvspc_core.perception.training import Trainer
from lvspc_core.testing.toys import toy_model

GRAY = ImageSpec(20, 24)
RGBD = ImageSpec(17, 15, streams=(3, 1), stream_names=("rgb", "depth"))


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def small_arch(spec: ImageSpec, members: int = 3, outputs: int = 2) -> Architecture:
    cfg = resolve_config("smoke").perception.model_copy(update={"members": members})
    return Architecture.build(cfg, spec, outputs)


@pytest.mark.parametrize("spec", [GRAY, RGBD], ids=["gray", "rgbd"])
def test_conv_output_size_matches_the_layers(spec: ImageSpec) -> None:
    arch = small_arch(spec)
    member = Member(arch)
    x = torch.zeros(1, spec.streams[0], spec.height, spec.width)
    assert member.convs[0](x).shape[1:] == (arch.conv_channels[-1], *arch.conv_output())


@settings(max_examples=15, deadline=None)
@given(
    members=st.integers(1, 4),
    batch=st.integers(1, 5),
    multi=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_grouped_equals_member_loop(members: int, batch: int, multi: bool, seed: int) -> None:
    spec = RGBD if multi else GRAY
    arch = small_arch(spec, members)
    loop = make_members(arch, seed)
    grouped = stack_members(loop)
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(batch, *spec.shape, generator=gen)
    reference = torch.stack([m(x) for m in loop])
    torch.testing.assert_close(grouped.forward_shared(x), reference, atol=1e-5, rtol=1e-5)
    per_member = torch.rand(members, batch, *spec.shape, generator=gen)
    reference = torch.stack([m(xi) for m, xi in zip(loop, per_member, strict=True)])
    torch.testing.assert_close(grouped.forward_members(per_member), reference, atol=1e-5, rtol=1e-5)


def test_stack_unstack_round_trip_is_exact() -> None:
    loop = make_members(small_arch(RGBD), 3)
    back = unstack_members(stack_members(loop))
    for a, b in zip(loop, back, strict=True):
        for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
            assert torch.equal(pa, pb), name


def test_members_differ_and_init_is_seeded() -> None:
    arch = small_arch(GRAY)
    a, b = make_members(arch, 5), make_members(arch, 5)
    assert torch.equal(a[1].out.weight, b[1].out.weight)
    assert not torch.equal(a[0].out.weight, a[1].out.weight)


@pytest.mark.parametrize("spec", [GRAY, RGBD], ids=["gray", "rgbd"])
def test_grouped_training_equals_loop_training(spec: ImageSpec) -> None:
    """One Adam on the summed loss == M independent Adam runs, in both forms, step for step."""
    arch = small_arch(spec, members=3)
    loop = Trainer(make_members(arch, 1), "loop", 1e-2)
    grouped = Trainer(make_members(arch, 1), "grouped", 1e-2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        x = torch.rand(3, 6, *spec.shape, generator=gen)
        y = torch.randn(3, 6, 2, generator=gen)
        assert loop.step(x, y) == pytest.approx(grouped.step(x, y), rel=1e-5)
    for a, b in zip(loop.current_members(), grouped.current_members(), strict=True):
        for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
            torch.testing.assert_close(pa, pb, atol=1e-5, rtol=1e-4)


@settings(max_examples=30, deadline=None)
@given(m=st.integers(1, 6), b=st.integers(1, 4), d=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_moment_matching_against_numpy(m: int, b: int, d: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(m, b, d)) * 3
    variances = rng.uniform(0.01, 2.0, size=(m, b, d))
    # Mixture moments: E[y] and E[y²] − E[y]², with E[y²] = mean over members of (σ² + μ²).
    ref_mean = means.mean(0)
    ref_var = (variances + means**2).mean(0) - ref_mean**2
    mean, var = combine_gaussians(torch.from_numpy(means), torch.from_numpy(variances))
    np.testing.assert_allclose(mean.numpy(), ref_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(var.numpy(), ref_var, rtol=1e-9, atol=1e-12)


def test_moment_matching_matches_mixture_samples() -> None:
    rng = np.random.default_rng(0)
    means, stds = np.array([-1.0, 0.5, 2.0]), np.array([0.3, 1.0, 0.5])
    comp = rng.integers(0, 3, 400_000)
    samples = rng.normal(means[comp], stds[comp])
    mean, var = combine_gaussians(torch.tensor(means)[:, None], torch.tensor(stds**2)[:, None])
    assert float(mean) == pytest.approx(samples.mean(), abs=0.01)
    assert float(var) == pytest.approx(samples.var(), rel=0.01)


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_beta_nll_scales_the_mean_gradient_by_var_to_the_beta(beta: float) -> None:
    """β-NLL: the value is the NLL weighted by var^β; d/dmean is (mean − target)·var^(β−1) / N (β = 1: MSE's)."""
    gen = torch.Generator().manual_seed(0)
    mean = torch.randn(64, 3, generator=gen, dtype=torch.float64).requires_grad_(True)
    var = torch.rand(64, 3, generator=gen, dtype=torch.float64) + 0.1
    target = torch.randn(64, 3, generator=gen, dtype=torch.float64)
    loss = gaussian_nll(mean, var, target, beta)
    loss.backward()
    plain = 0.5 * (torch.log(2 * math.pi * var) + (target - mean.detach()) ** 2 / var)
    torch.testing.assert_close(loss.detach(), (plain * var**beta).mean())
    torch.testing.assert_close(mean.grad, (mean.detach() - target) * var ** (beta - 1) / mean.numel())


def test_nll_equals_torch_gaussian_nll_loss() -> None:
    gen = torch.Generator().manual_seed(3)
    mean, target = torch.randn(50, 3, generator=gen), torch.randn(50, 3, generator=gen)
    var = torch.rand(50, 3, generator=gen) + 0.05
    ref = torch.nn.GaussianNLLLoss(full=True, eps=1e-12)(mean, target, var)
    torch.testing.assert_close(gaussian_nll(mean, var, target), ref)
    closed = 0.5 * math.log(2 * math.pi * 0.25) + 0.5 * (1.5**2) / 0.25
    assert float(gaussian_nll(torch.zeros(1), torch.full((1,), 0.25), torch.full((1,), 1.5))) == pytest.approx(closed)


def test_variance_is_floored_by_min_std() -> None:
    raw = torch.tensor([[0.0, -50.0], [1.0, 3.0]])
    mean, var = split_output(raw, 0.01)
    assert torch.equal(mean, raw[:, :1])
    assert float(var[0, 0]) == pytest.approx(0.01**2, rel=1e-4)
    assert float(var[1, 0]) == pytest.approx((math.log1p(math.exp(3.0)) + 0.01) ** 2, rel=1e-6)


def _toy_ensemble(tmp_path: Path, spec: ImageSpec = ImageSpec(16, 16)) -> tuple[Path, list[Member], Normaliser]:
    model = toy_model()
    arch = small_arch(spec, members=2, outputs=model.observation_dim)
    members = make_members(arch, 0)
    norm = Normaliser(np.array([0.5]), np.array([2.0]))
    path = save_checkpoint(tmp_path / "e.pt", members, norm, model, spec, ["x"], {"dataset": {"seed": 0}})
    return path, members, norm


def test_checkpoint_round_trip_predicts_in_world_units(tmp_path: Path) -> None:
    spec = ImageSpec(16, 16)
    path, members, norm = _toy_ensemble(tmp_path, spec)
    ens = load_ensemble(path, toy_model(), spec, torch.device("cpu"))
    assert isinstance(ens, Ensemble) and ens.members == 2 and ens.metadata["dataset"] == {"seed": 0}
    x = torch.rand(4, *spec.shape, generator=torch.Generator().manual_seed(0))
    means, variances = ens.predict_members(x)
    with torch.no_grad():
        raw_mean, raw_var = split_output(torch.stack([m(x) for m in members]), members[0].arch.min_std)
    torch.testing.assert_close(means, raw_mean * 2.0 + 0.5, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(variances, raw_var * 4.0, atol=1e-5, rtol=1e-5)
    mean, var = ens.predict(x)
    assert mean.shape == (4, 1) and var.shape == (4, 1)
    big = torch.rand(GROUPED_MAX_BATCH + 3, *spec.shape, generator=torch.Generator().manual_seed(1))
    both = ens.predict_members(torch.cat([x, big]))  # the loop path (large batch) agrees with the grouped one
    torch.testing.assert_close(both[0][:, :4], means, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(both[1][:, :4], variances, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(var, variances.mean(0) + means.var(0, unbiased=False))
    with pytest.raises(ValueError, match=r"images must be \[B, 1, 16, 16\]"):
        ens.predict(torch.rand(1, 16, 16))


def test_loading_for_another_model_or_image_is_a_clear_error(tmp_path: Path) -> None:
    spec = ImageSpec(16, 16)
    path, _, _ = _toy_ensemble(tmp_path, spec)
    other = dataclasses.replace(toy_model(), name="other_model")
    with pytest.raises(EnsembleMismatchError, match="trained for simple model 'toy_integrator', not 'other_model'"):
        load_ensemble(path, other, spec, torch.device("cpu"))
    relabelled = dataclasses.replace(toy_model(), state_names=("position", "v"))
    with pytest.raises(EnsembleMismatchError, match=r"predicts y = \['x'\]"):
        load_ensemble(path, relabelled, spec, torch.device("cpu"))
    with pytest.raises(EnsembleMismatchError, match="trained on images"):
        load_ensemble(path, toy_model(), ImageSpec(32, 32), torch.device("cpu"))
    junk = tmp_path / "junk.pt"
    torch.save({"weights": 1}, junk)
    with pytest.raises(ArtifactError, match="old pickle-based format.*train a new one"):
        load_ensemble(junk, toy_model(), spec, torch.device("cpu"))
    save_tree(tmp_path / "tree", {"weights": 1})
    with pytest.raises(ArtifactError, match="not an lvspc ensemble checkpoint"):
        load_ensemble(tmp_path / "tree", toy_model(), spec, torch.device("cpu"))
