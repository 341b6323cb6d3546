"""Throughput of a repeated call for `make bench`: the median rate of several timed windows.

A shared 2-core host has busy moments; one window that meets one moves the median little. The
median, not the best, so a reported rate is one the host really gave for most of the run."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

WINDOWS = 5  # timed windows per figure; rows report it as "windows"


def median_rate(run_once: Callable[[], int], window_s: float = 0.4, windows: int = WINDOWS) -> float:
    """Units per second (run_once returns how many units it did) as the median over `windows`
    windows of at least `window_s` seconds and one call each."""
    rates = []
    for _ in range(windows):
        count, start = 0, time.perf_counter()
        while count == 0 or time.perf_counter() - start < window_s:
            count += run_once()
        rates.append(count / (time.perf_counter() - start))
    return float(np.median(rates))
