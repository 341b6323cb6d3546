"""Progress of a long multi-stage job on stderr: a line when each stage starts and ends, and every
`every` seconds a heartbeat with the stage, the elapsed time, what its workers report (e.g. the
training steps their logs reached) and an ETA from each stage's expected seconds, rescaled by how
fast the finished stages ran against their expectation."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 60}:{seconds % 60:02d}"


class StageProgress:
    def __init__(self, name: str, expected_s: dict[str, float], stream: TextIO | None = None, every: float = 30.0):
        self.name, self.expected, self.every = name, dict(expected_s), every
        self.stream = stream or sys.stderr
        self.done: dict[str, float] = {}
        self.started = time.time()

    def eta(self, stage: str, elapsed: float) -> float:
        """Seconds left: the rest of this stage and the stages after it, at the pace of those done."""
        finished = sum(self.expected.get(s, 0.0) for s in self.done)
        pace = sum(self.done.values()) / finished if finished > 0 else 1.0
        later = [s for s in self.expected if s not in self.done and s != stage]
        return pace * (max(0.0, self.expected.get(stage, 0.0) - elapsed / pace) + sum(self.expected[s] for s in later))

    def line(self, stage: str, elapsed: float, detail: str = "") -> str:
        order = list(self.expected)
        k = order.index(stage) + 1 if stage in order else len(self.done) + 1
        clock = _clock(time.time() - self.started)
        text = f"[{self.name} {clock}] stage {k}/{len(order)} {stage}: {_clock(elapsed)} elapsed"
        return text + (f"; {detail}" if detail else "") + f"; ETA {_clock(self.eta(stage, elapsed))}"

    @contextmanager
    def stage(self, stage: str, report: Callable[[], str] = lambda: "") -> Iterator[None]:
        """Time `stage`, printing its start, a heartbeat with `report()` meanwhile, and its end."""
        began = time.time()
        self._print(self.line(stage, 0.0, "started"))
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(self.every):
                self._print(self.line(stage, time.time() - began, report()))

        thread = threading.Thread(target=beat, name="stage-progress", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
            self.done[stage] = time.time() - began
            self._print(
                f"[{self.name} {_clock(time.time() - self.started)}] stage {stage} done in {_clock(self.done[stage])}"
            )

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
