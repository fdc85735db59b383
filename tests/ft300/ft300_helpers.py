"""Helpers for the FT300 integration tests: collectors that tests can wait on (conditions, never sleeps)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, TypeVar

from pcnl_rig.drivers.ft300 import codec
from pcnl_rig.records import WrenchSample

T = TypeVar("T")


class Recorder(Generic[T]):
    """A callback that keeps everything it is given and lets a test wait for a condition on it."""

    def __init__(self) -> None:
        self.items: list[T] = []
        self._cond = threading.Condition()

    def __call__(self, item: T) -> None:
        with self._cond:
            self.items.append(item)
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[list[T]], bool], timeout: float = 10.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.items), timeout)

    def wait_count(self, n: int, timeout: float = 10.0) -> bool:
        return self.wait_for(lambda s: len(s) >= n, timeout)


class Collector(Recorder[WrenchSample]):
    """Recorder of samples."""

    @property
    def samples(self) -> list[WrenchSample]:
        return self.items

    def counts(self) -> list[codec.RawCounts]:
        return [codec.wrench_to_counts(s.wrench) for s in list(self.items)]
