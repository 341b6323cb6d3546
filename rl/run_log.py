"""Run logs: a CSV (rewritten atomically, so a resumed run drops rows past its checkpoint) and
TensorBoard scalars when tensorboard is installed."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from navplan.envs.atomic import atomic_path


def finished_summary(folder: str | Path, step: int, steps: int) -> dict | None:
    """The summary a run wrote when it finished, if its checkpoint is at its last step: a finished
    run started again (a bench reusing its runs) returns it and rewrites nothing."""
    path = Path(folder) / "summary.json"
    return json.loads(path.read_text()) if step >= steps and path.exists() else None


class RunLog:
    def __init__(self, folder: str | Path, resume_step: int = 0, tensorboard: bool = True):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / "log.csv"
        self.rows: list[dict] = []
        if self.path.exists() and resume_step > 0:
            with open(self.path, newline="") as handle:
                self.rows = [row for row in csv.DictReader(handle) if int(float(row["step"])) <= resume_step]
        self.writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.writer = SummaryWriter(str(self.folder / "tensorboard"), purge_step=resume_step + 1 if resume_step else None)
            except ImportError:
                self.writer = None

    def log(self, step: int, values: dict[str, float]) -> None:
        row = {"step": step, **{k: float(v) for k, v in values.items()}}
        self.rows.append(row)
        if self.writer is not None:
            for key, value in values.items():
                self.writer.add_scalar(key, float(value), step)
        self._write()

    def _write(self) -> None:
        fields = list(dict.fromkeys(key for row in self.rows for key in row))
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=fields)
        writer.writeheader()
        writer.writerows(self.rows)
        with atomic_path(self.path) as tmp:
            tmp.write_text(buffer.getvalue())

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
