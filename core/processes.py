"""Worker processes that die with their parent.

A process pool's workers outlive a parent killed with SIGKILL: they finish their task and write its
output though no one is there to use it (and a rerun may be writing the same parts). Every pool of
navplan starts its workers with `exit_with_parent`, a watchdog thread that ends the worker within
a second of its parent's death.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

POLL_S = 0.5


def exit_with_parent(parent: int | None = None) -> None:
    """Start a daemon thread that exits this process as soon as `parent` (default: the current
    parent) is gone: re-parented processes see another parent id."""
    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _start_worker(parent: int, initializer: Callable | None, args: tuple) -> None:
    exit_with_parent(parent)
    if initializer is not None:
        initializer(*args)


def process_pool(workers: int, initializer: Callable | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A pool of `workers` spawned processes (no inherited threads or locks) that exit when this
    process dies."""
    return ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_start_worker,
        initargs=(os.getpid(), initializer, initargs),
    )
