"""Experience replay for pixel agents: whole episodes of uint8 frames with the actions and rewards between.

Frames are stored once, as episodes (``T + 1`` frames around ``T`` transitions), and frame stacks or
sequence chunks are cut out at sampling time. Storing each transition's stacked observation and next
observation, as CURL's reference code does, would hold every frame ``2 × stack`` times: at 100k transitions
of 3 stacked 64×64 RGBD frames that is 10 GB instead of 1.6 GB. CURL samples transitions, PlaNet sequence
chunks, from the same store. The capacity counts transitions; when it is exceeded the oldest whole episodes
go. All randomness comes from the caller's ``torch.Generator``, so a resumed run draws the same batches.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass(frozen=True)
class TransitionBatch:
    """``B`` transitions with stacked frames (oldest first along the channels), all numpy."""

    observations: np.ndarray  # uint8 [B, stack·C, H, W]
    actions: np.ndarray  # float32 [B, k]
    rewards: np.ndarray  # float32 [B]
    next_observations: np.ndarray  # uint8 [B, stack·C, H, W]
    not_done: np.ndarray  # float32 [B]: 0 after a terminal transition (a time limit still bootstraps)


@dataclass(frozen=True)
class ChunkBatch:
    """``B`` chunks of ``L`` consecutive frames from within one episode each, padded past the episode's end."""

    frames: np.ndarray  # uint8 [B, L, C, H, W]
    actions: np.ndarray  # float32 [B, L-1, k]: actions[:, t] leads from frames[:, t] to frames[:, t+1]
    rewards: np.ndarray  # float32 [B, L-1]: the reward of actions[:, t]
    mask: np.ndarray  # float32 [B, L]: 1 for a real frame, 0 for padding


class _Episode:
    """One episode's arrays; the open one grows by doubling."""

    def __init__(self, frames: np.ndarray, actions: np.ndarray, rewards: np.ndarray, length: int, terminated: bool):
        self.frames, self.actions, self.rewards = frames, actions, rewards
        self.length = length  # transitions
        self.terminated = terminated

    @classmethod
    def opened(cls, first_frame: np.ndarray, action_dim: int) -> _Episode:
        frames = np.empty((16, *first_frame.shape), dtype=np.uint8)
        frames[0] = first_frame
        return cls(frames, np.empty((16, action_dim), dtype=np.float32), np.empty(16, dtype=np.float32), 0, False)

    def append(self, action: np.ndarray, reward: float, frame: np.ndarray) -> None:
        if self.length + 1 == len(self.frames):
            self.frames = np.concatenate([self.frames, np.empty_like(self.frames)])
            self.actions = np.concatenate([self.actions, np.empty_like(self.actions)])
            self.rewards = np.concatenate([self.rewards, np.empty_like(self.rewards)])
        self.actions[self.length] = action
        self.rewards[self.length] = reward
        self.length += 1
        self.frames[self.length] = frame

    def trim(self) -> None:
        self.frames = self.frames[: self.length + 1].copy()
        self.actions = self.actions[: self.length].copy()
        self.rewards = self.rewards[: self.length].copy()


class EpisodeReplay:
    """Episodes of ``uint8 [C, H, W]`` frames; at most ``capacity`` transitions (whole episodes are dropped)."""

    def __init__(self, frame_shape: tuple[int, int, int], action_dim: int, capacity: int) -> None:
        self.frame_shape = tuple(frame_shape)
        self.action_dim = action_dim
        self.capacity = capacity
        self._episodes: list[_Episode] = []
        self._open: _Episode | None = None

    # ----------------------------------------------------------------------------------------- filling

    @property
    def is_open(self) -> bool:
        return self._open is not None

    @property
    def transitions(self) -> int:
        return sum(e.length for e in self._all())

    @property
    def episodes(self) -> int:
        """Finished episodes held."""
        return len(self._episodes)

    def start(self, frame: np.ndarray) -> None:
        if self._open is not None:
            raise RuntimeError("replay: an episode is already open; finish() it before start()")
        self._open = _Episode.opened(self._check(frame), self.action_dim)

    def add(self, action: np.ndarray, reward: float, next_frame: np.ndarray, terminated: bool) -> None:
        if self._open is None:
            raise RuntimeError("replay: add() before start(); start each episode with its first frame")
        self._open.append(np.asarray(action, dtype=np.float32), float(reward), self._check(next_frame))
        self._open.terminated = bool(terminated)

    def finish(self) -> None:
        """Close the open episode (if it holds a transition) and drop the oldest beyond the capacity."""
        episode, self._open = self._open, None
        if episode is None or episode.length == 0:
            return
        episode.trim()
        self._episodes.append(episode)
        total = self.transitions
        while total > self.capacity and len(self._episodes) > 1:
            total -= self._episodes.pop(0).length

    def _check(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.shape != self.frame_shape:
            raise ValueError(
                f"replay: frames must be uint8 {list(self.frame_shape)}, got {frame.dtype} {list(frame.shape)}"
            )
        return frame

    def _all(self) -> list[_Episode]:
        return self._episodes + ([self._open] if self._open is not None and self._open.length else [])

    # ----------------------------------------------------------------------------------------- sampling

    def sample_transitions(self, batch: int, stack: int, generator: torch.Generator) -> TransitionBatch:
        """Uniform over stored transitions (the open episode's too); a stack before an episode's first frame
        repeats that frame, as an agent's stack does right after ``reset``."""
        episodes = self._all()
        lengths = np.array([e.length for e in episodes])
        if not lengths.sum():
            raise RuntimeError("replay: sample_transitions() on an empty buffer")
        index = torch.randint(int(lengths.sum()), (batch,), generator=generator).numpy()
        ends = np.cumsum(lengths)
        which = np.searchsorted(ends, index, side="right")
        steps = index - (ends[which] - lengths[which])
        back = np.arange(stack - 1, -1, -1)
        obs, nxt = [], []
        actions = np.empty((batch, self.action_dim), dtype=np.float32)
        rewards = np.empty(batch, dtype=np.float32)
        not_done = np.ones(batch, dtype=np.float32)
        for b, (e, t) in enumerate(zip(which, steps, strict=True)):
            ep = episodes[e]
            obs.append(ep.frames[np.maximum(t - back, 0)])
            nxt.append(ep.frames[np.maximum(t + 1 - back, 0)])
            actions[b] = ep.actions[t]
            rewards[b] = ep.rewards[t]
            if ep.terminated and t == ep.length - 1:
                not_done[b] = 0.0
        c, h, w = self.frame_shape
        return TransitionBatch(
            np.stack(obs).reshape(batch, stack * c, h, w),
            actions,
            rewards,
            np.stack(nxt).reshape(batch, stack * c, h, w),
            not_done,
        )

    def sample_chunks(self, batch: int, length: int, generator: torch.Generator) -> ChunkBatch:
        """Episodes uniformly, then a start uniform over those where ``length`` frames fit (PlaNet's
        sampling); an episode shorter than ``length`` frames gives one chunk padded at its end."""
        episodes = self._all()
        if not episodes:
            raise RuntimeError("replay: sample_chunks() on an empty buffer")
        which = torch.randint(len(episodes), (batch,), generator=generator).numpy()
        frames = np.zeros((batch, length, *self.frame_shape), dtype=np.uint8)
        actions = np.zeros((batch, length - 1, self.action_dim), dtype=np.float32)
        rewards = np.zeros((batch, length - 1), dtype=np.float32)
        mask = np.zeros((batch, length), dtype=np.float32)
        for b, e in enumerate(which):
            ep = episodes[e]
            starts = max(ep.length + 1 - length, 0) + 1
            s = int(torch.randint(starts, (1,), generator=generator))
            n = min(length, ep.length + 1 - s)
            frames[b, :n] = ep.frames[s : s + n]
            actions[b, : n - 1] = ep.actions[s : s + n - 1]
            rewards[b, : n - 1] = ep.rewards[s : s + n - 1]
            mask[b, :n] = 1.0
        return ChunkBatch(frames, actions, rewards, mask)

    # ----------------------------------------------------------------------------------------- state

    def state_dict(self) -> dict[str, Any]:
        """The finished episodes as flat arrays (an open episode is refused: save between episodes)."""
        if self._open is not None:
            raise RuntimeError("replay: state_dict() while an episode is open; call end_episode() first")
        eps = self._episodes
        return {
            "frames": np.concatenate([e.frames for e in eps]) if eps else np.zeros((0, *self.frame_shape), np.uint8),
            "actions": np.concatenate([e.actions for e in eps]) if eps else np.zeros((0, self.action_dim), np.float32),
            "rewards": np.concatenate([e.rewards for e in eps]) if eps else np.zeros(0, np.float32),
            "lengths": np.array([e.length for e in eps], dtype=np.int64),
            "terminated": np.array([e.terminated for e in eps], dtype=bool),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        frames = np.asarray(state["frames"], dtype=np.uint8)
        actions = np.asarray(state["actions"], dtype=np.float32)
        rewards = np.asarray(state["rewards"], dtype=np.float32)
        lengths = np.asarray(state["lengths"], dtype=np.int64)
        terminated = np.asarray(state["terminated"], dtype=bool)
        if frames.shape[1:] != self.frame_shape or actions.shape[1:] != (self.action_dim,):
            raise ValueError(
                f"replay: the checkpoint holds frames {list(frames.shape[1:])} and actions of "
                f"{list(actions.shape[1:])}, this agent takes {list(self.frame_shape)} and [{self.action_dim}]"
            )
        self._open = None
        self._episodes = []
        f = a = 0
        for n, term in zip(lengths.tolist(), terminated.tolist(), strict=True):
            self._episodes.append(
                _Episode(frames[f : f + n + 1].copy(), actions[a : a + n].copy(), rewards[a : a + n].copy(), n, term)
            )
            f, a = f + n + 1, a + n
