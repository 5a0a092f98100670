"""Polls the store for a run's progress, for the progress bar of any executor."""

from __future__ import annotations

import threading
from collections.abc import Sequence

from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import Store, StoreError


def counts(store: Store, keys: Sequence[str]) -> tuple[int, int, float]:
    """(done, running, summed progress of the running cells) among ``keys``."""
    states = store.cell_states(keys)
    done = sum(1 for s in states.values() if s == "done")
    running = sum(1 for s in states.values() if s == "running")
    return done, running, store.running_progress(keys)


class Monitor:
    """A thread that redraws ``bar`` from the store every ``period`` seconds.

    It opens the store once, and never creates it: a store deleted during the run
    stops the drawing (the worker reports the fault) instead of being recreated.
    """

    def __init__(self, store_path: str, keys: Sequence[str], bar: ProgressBar, period: float = 1.0) -> None:
        self._path, self._keys, self._bar, self._period = store_path, list(keys), bar, period
        self._store: Store | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="perdpp-progress", daemon=True)

    def __enter__(self) -> Monitor:
        self._store = Store(self._path, create=False)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        try:
            self._draw()
        except StoreError:
            pass  # the worker's own error says what happened to the store
        finally:
            self._bar.close()
            if self._store is not None:
                self._store.close()

    def _draw(self) -> None:
        assert self._store is not None
        self._store.check_file()
        done, running, partial = counts(self._store, self._keys)
        # ``keys`` are the cells this run has to do; the bar counts the experiment's cells, those done before too.
        self._bar.update(self._bar.done_before + done, running, partial)

    def _run(self) -> None:
        try:
            while True:
                self._draw()
                if self._stop.wait(self._period):
                    return
        except StoreError:
            return
