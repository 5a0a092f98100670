"""Where a lockstep run's wall time goes, and its progress reports: shared by both trainers."""

from __future__ import annotations

import time
from collections.abc import Callable


class RunClock:
    """Wall time of one run split into ``env_s``, ``learner_s``, ``sampler_s``, ``clustering_s``, ``other_s``.

    ``other_s`` is what the named parts leave of the wall time (segmenter bookkeeping,
    episode records, greedy rollouts). ``progress(done, total)``, when given, is called
    about 100 times over the run, and at its last step.
    """

    def __init__(self, total_steps: int, progress: Callable[[int, int], None] | None) -> None:
        self.split = {"env_s": 0.0, "learner_s": 0.0, "sampler_s": 0.0, "clustering_s": 0.0, "other_s": 0.0}
        self.total_steps = total_steps
        self._progress = progress
        self._every = max(1, total_steps // 100)
        self.start = time.perf_counter()

    def add(self, env_s: float = 0.0, learner_s: float = 0.0, sampler_s: float = 0.0) -> None:
        """Charge seconds to the env, the learner and the sampler."""
        self.split["env_s"] += env_s
        self.split["learner_s"] += learner_s
        self.split["sampler_s"] += sampler_s

    def step_done(self, step: int) -> None:
        """Env step ``step`` (0-based) is finished: report progress when due."""
        done = step + 1
        if self._progress is not None and (done % self._every == 0 or done == self.total_steps):
            self._progress(done, self.total_steps)

    def finish(self, clustering_s: float) -> float:
        """Close the run: sets ``clustering_s`` and ``other_s``; returns the wall time."""
        wall = time.perf_counter() - self.start
        self.split["clustering_s"] = clustering_s
        self.split["other_s"] = max(0.0, wall - sum(v for k, v in self.split.items() if k != "other_s"))
        return wall
