"""The episodic uint8 replay: every sampled stack and chunk against the episodes as they were recorded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lvspc_core.contracts.safe_io import load_tree, save_tree

from lvspc_baselines.replay import EpisodeReplay

SHAPE = (2, 3, 3)


def _frame(episode: int, t: int) -> np.ndarray:
    """A frame that names its episode and time step in its pixels."""
    frame = np.empty(SHAPE, dtype=np.uint8)
    frame[0], frame[1] = episode, t
    return frame


def _fill(replay: EpisodeReplay, lengths: list[int], terminated: list[bool]) -> None:
    for e, (n, term) in enumerate(zip(lengths, terminated, strict=True)):
        replay.start(_frame(e, 0))
        for t in range(n):
            replay.add(np.array([e + t / 100], dtype=np.float32), 10 * e + t, _frame(e, t + 1), term and t == n - 1)
        replay.finish()


def _decode(stack: np.ndarray) -> list[tuple[int, int]]:
    """(episode, t) of each frame in a stack ``[S·C, H, W]``."""
    frames = stack.reshape(-1, *SHAPE)
    return [(int(f[0, 0, 0]), int(f[1, 0, 0])) for f in frames]


def test_transition_stacks_repeat_the_first_frame_and_only_terminals_stop_bootstrapping() -> None:
    replay = EpisodeReplay(SHAPE, 1, capacity=100)
    _fill(replay, [4, 3], [True, False])  # the second ends at a time limit
    batch = replay.sample_transitions(200, 3, torch.Generator().manual_seed(0))
    seen = set()
    for obs, nxt, action, reward, nd in zip(
        batch.observations, batch.next_observations, batch.actions[:, 0], batch.rewards, batch.not_done, strict=True
    ):
        (e, t0), (_, t1), (_, t) = _decode(obs)
        assert (t0, t1) == (max(t - 2, 0), max(t - 1, 0))
        assert _decode(nxt) == [(e, max(t - 1, 0)), (e, t), (e, t + 1)]
        assert action == pytest.approx(e + t / 100) and reward == 10 * e + t
        assert nd == (0.0 if (e, t) == (0, 3) else 1.0)
        seen.add((e, t))
    assert seen == {(0, t) for t in range(4)} | {(1, t) for t in range(3)}


def test_chunks_are_consecutive_frames_of_one_episode_padded_past_its_end() -> None:
    replay = EpisodeReplay(SHAPE, 1, capacity=100)
    _fill(replay, [9, 2], [False, False])
    batch = replay.sample_chunks(64, 5, torch.Generator().manual_seed(1))
    for frames, actions, rewards, mask in zip(batch.frames, batch.actions, batch.rewards, batch.mask, strict=True):
        n = int(mask.sum())
        ids = _decode(frames[:n].reshape(-1, *SHAPE[1:]))
        e, start = ids[0]
        assert n == (5 if e == 0 else 3)
        assert ids == [(e, start + k) for k in range(n)]
        np.testing.assert_allclose(actions[: n - 1, 0], [e + (start + k) / 100 for k in range(n - 1)], rtol=1e-6)
        assert rewards[: n - 1].tolist() == [10 * e + start + k for k in range(n - 1)]
        assert mask[:n].all() and not mask[n:].any() and not frames[n:].any()


def test_the_oldest_whole_episodes_go_beyond_the_capacity() -> None:
    replay = EpisodeReplay(SHAPE, 1, capacity=10)
    _fill(replay, [4, 4, 4], [False] * 3)
    assert replay.episodes == 2 and replay.transitions == 8
    batch = replay.sample_transitions(50, 1, torch.Generator().manual_seed(2))
    assert {e for e, _ in (_decode(o)[0] for o in batch.observations)} == {1, 2}


def test_state_round_trips_through_safe_io(tmp_path) -> None:
    replay = EpisodeReplay(SHAPE, 1, capacity=100)
    _fill(replay, [3, 5], [True, False])
    path = save_tree(tmp_path / "replay.safetensors", replay.state_dict())
    restored = EpisodeReplay(SHAPE, 1, capacity=100)
    restored.load_state_dict(load_tree(path, remedy="rerun"))
    a = replay.sample_transitions(20, 2, torch.Generator().manual_seed(3))
    b = restored.sample_transitions(20, 2, torch.Generator().manual_seed(3))
    for field in ("observations", "actions", "rewards", "next_observations", "not_done"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    with pytest.raises(ValueError, match="frames"):
        EpisodeReplay((1, 3, 3), 1, capacity=100).load_state_dict(replay.state_dict())
    with pytest.raises(ValueError, match="uint8"):
        replay.start(np.zeros(SHAPE, dtype=np.float32))
