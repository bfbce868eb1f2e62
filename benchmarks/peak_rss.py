"""Peak resident memory of a block, for the benchmarks that print it (daily, delta).

Why not ``resource.getrusage``: its ru_maxrss is the process's peak since it started, so a
benchmark that measures several stages one after another could not tell which one peaked.
"""

from __future__ import annotations

import threading
import time

import psutil


class PeakRSS:
    """Peak resident set size of this process while the ``with`` block runs, sampled every
    ``every_s`` seconds (default 20 ms): ``peak`` bytes, ``peak_mib`` and ``growth_mib`` (MiB
    above the resident size at the block's start)."""

    def __init__(self, every_s: float = 0.02):
        self.every_s = float(every_s)

    def __enter__(self):
        self.proc, self.peak, self._stop = psutil.Process(), 0, threading.Event()
        self.base = self.proc.memory_info().rss
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(self.every_s)

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.proc.memory_info().rss)

    @property
    def peak_mib(self) -> float:
        return self.peak / 2**20

    @property
    def growth_mib(self) -> float:
        return (self.peak - self.base) / 2**20
