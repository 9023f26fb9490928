"""Contract checks for a :class:`~lvspc_core.contracts.specs.RendererSpec` (and the renderer its factory builds).

Offline data collection trusts the renderer blindly: images of the declared shape and range, batches equal to
their rows, reproducible from a seed, and a domain randomization that really changes the images while the
state still shows in them. States come from the renderer's own simple model.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lvspc_core.contracts.specs import RendererSpec, SimpleModel
from lvspc_core.testing.registry import check
from lvspc_core.testing.subject import Subject

SEED = 0
BATCH = 6
#: a batch may differ from its rows by float round-off (vectorised arithmetic), not more.
BATCH_TOL = 1e-5
#: images whose mean absolute difference is below this count as "the same picture".
DISTINCT = 1e-3


def _states(model: SimpleModel, count: int = BATCH, seed: int = SEED) -> np.ndarray:
    return np.asarray(model.sample_states(np.random.default_rng(seed), count), dtype=np.float64)


def _rows(appearance: Mapping[str, np.ndarray], index: np.ndarray | slice) -> dict[str, np.ndarray]:
    return {key: np.asarray(value)[index] for key, value in appearance.items()}


def _render(spec: RendererSpec, states: np.ndarray, seed: int = SEED) -> np.ndarray:
    renderer = spec.factory()
    appearance = renderer.sample_appearance(np.random.default_rng(seed), len(states))
    return np.asarray(renderer.render(states, appearance))


def _mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(np.float64) - b.astype(np.float64))))


@check("renderer", quick=True)
def check_renderer_image_spec(subject: Subject[RendererSpec]) -> None:
    """Images are float32 [B, C, H, W] of the declared spec, finite and inside [low, high]."""
    spec, model = subject.spec, subject.paired_model()
    renderer = spec.factory()
    assert renderer.image_spec == spec.image_spec, (
        f"the renderer's image_spec {renderer.image_spec} differs from the registered one {spec.image_spec}"
    )
    appearance = renderer.sample_appearance(np.random.default_rng(SEED), BATCH)
    for key, value in appearance.items():
        assert np.shape(value)[:1] == (BATCH,), f"appearance[{key!r}] has shape {np.shape(value)}, first axis must be {BATCH}"
    images = renderer.render(_states(model), appearance)
    assert isinstance(images, np.ndarray), f"render returned {type(images).__name__}, expected a numpy array"
    expected = (BATCH, *spec.image_spec.shape)
    assert images.shape == expected, f"render gave images of shape {images.shape}, expected {expected} [B, C, H, W]"
    assert images.dtype == np.float32, f"render gave dtype {images.dtype}, expected float32"
    assert np.all(np.isfinite(images)), "render gave non-finite pixels"
    lo, hi = spec.image_spec.low, spec.image_spec.high
    assert images.min() >= lo and images.max() <= hi, (
        f"pixel values span [{images.min():.4g}, {images.max():.4g}], outside the declared [{lo}, {hi}]"
    )


@check("renderer")
def check_renderer_batch_matches_single(subject: Subject[RendererSpec]) -> None:
    """Rendering a batch equals rendering its rows one at a time with the matching appearance rows."""
    spec, model = subject.spec, subject.paired_model()
    renderer = spec.factory()
    states = _states(model)
    appearance = renderer.sample_appearance(np.random.default_rng(SEED), len(states))
    batch = np.asarray(renderer.render(states, appearance))
    for i in range(len(states)):
        one = np.asarray(renderer.render(states[i : i + 1], _rows(appearance, slice(i, i + 1))))
        err = float(np.max(np.abs(one[0].astype(np.float64) - batch[i])))
        assert err <= BATCH_TOL, f"row {i} of a batch differs from rendering it alone by up to {err:.3g}"


@check("renderer")
def check_renderer_seeded(subject: Subject[RendererSpec]) -> None:
    """Same seed → same appearance and same images, from one renderer and from a freshly built one."""
    spec, model = subject.spec, subject.paired_model()
    states = _states(model)
    renderer = spec.factory()
    first = renderer.sample_appearance(np.random.default_rng(SEED), len(states))
    second = renderer.sample_appearance(np.random.default_rng(SEED), len(states))
    assert first.keys() == second.keys(), "sample_appearance returned different keys for the same seed"
    for key in first:
        assert np.array_equal(np.asarray(first[key]), np.asarray(second[key])), (
            f"appearance[{key!r}] differs for two generators with the same seed"
        )
    a = np.asarray(renderer.render(states, first))
    b = np.asarray(renderer.render(states, first))
    assert np.array_equal(a, b), "rendering the same states and appearance twice gave different images"
    c = _render(spec, states)
    assert np.array_equal(a, c), "a second renderer from the factory gave different images for the same seed"


@check("renderer")
def check_renderer_randomizes_appearance(subject: Subject[RendererSpec]) -> None:
    """Domain randomization: one state under different sampled appearances gives different images."""
    spec, model = subject.spec, subject.paired_model()
    renderer = spec.factory()
    state = np.repeat(_states(model, 1), BATCH, axis=0)
    appearance = renderer.sample_appearance(np.random.default_rng(SEED), BATCH)
    images = np.asarray(renderer.render(state, appearance))
    diffs = [_mean_abs(images[0], images[i]) for i in range(1, BATCH)]
    assert max(diffs) > DISTINCT, (
        f"{BATCH} appearances of the same state gave the same image (mean |difference| ≤ {max(diffs):.3g}): "
        "sample_appearance does not randomize what is drawn"
    )


@check("renderer")
def check_renderer_states_differ(subject: Subject[RendererSpec]) -> None:
    """Different states under one appearance give different images (the state is visible in the image)."""
    spec, model = subject.spec, subject.paired_model()
    renderer = spec.factory()
    states = _states(model, 2 * BATCH, seed=SEED + 1)
    one = renderer.sample_appearance(np.random.default_rng(SEED), 1)
    appearance = _rows(one, np.zeros(len(states), dtype=int))
    images = np.asarray(renderer.render(states, appearance))
    same = [i for i in range(len(states) - 1) if _mean_abs(images[i], images[i + 1]) <= DISTINCT]
    assert len(same) <= (len(states) - 1) // 2, (
        f"{len(same)} of {len(states) - 1} pairs of different sampled states gave the same image under one "
        "appearance: the rendering does not depend on the state"
    )
