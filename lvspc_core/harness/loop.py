"""Algorithm 1's outer loop, for any learner: an episode, learning from it, an evaluation where the protocol
says so, then the commit of the episode's records and the learner's state.

LVSPC (:class:`lvspc_core.algorithm.LvspcLearner`) and every RL baseline
(:class:`lvspc_core.harness.baseline.BaselineLearner`) run through this one loop, so they are recorded, resumed
and evaluated alike; the learner only meets the :class:`~lvspc_core.contracts.protocol.Learner` contract.
"""

from __future__ import annotations

import time
from typing import Any

from tqdm.auto import tqdm

from lvspc_core.contracts.protocol import Learner, evaluates_after
from lvspc_core.harness.recorder import RunRecorder


def train(learner: Learner[Any], recorder: RunRecorder, first: int, episodes: int, eval_every: int, desc: str, progress: bool) -> None:
    """Algorithm 1 from episode ``first`` to ``episodes``: an episode, learning from it, an evaluation where
    the protocol says so (and one before the first episode), then the commit of its records and state."""
    if not recorder.evaluations:
        _evaluate(learner, recorder, 0)
    for k in tqdm(range(first, episodes + 1), desc=desc, disable=not progress, initial=first - 1, total=episodes):
        result = learner.episode(k)
        recorder.record_episode(k, learner.learn(k, result))
        if evaluates_after(k, eval_every, episodes):
            _evaluate(learner, recorder, k)
        recorder.commit(k, learner.state())


def _evaluate(learner: Learner[Any], recorder: RunRecorder, after: int) -> None:
    tick = time.perf_counter()
    result = learner.evaluate(after)
    recorder.record_evaluation(after, result, time.perf_counter() - tick)
