"""Run folders: the claim a run makes on its folder (its fingerprint: a run resumes or reuses only
its own work, never another config's), and the logs, a CSV (rewritten atomically, so a resumed run
drops rows past its checkpoint) and TensorBoard scalars when tensorboard is installed."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import shutil
from pathlib import Path

from navplan.core.atomic import atomic_path
from navplan.core.fingerprint import check_fingerprint, make_fingerprint, read_fingerprint, write_fingerprint

RUN_FILES = ("checkpoint.pt", "summary.json", "log.csv", "config.json", "fingerprint.json")
RUN_FOLDERS = ("best", "tensorboard")
UNFINGERPRINTED = ("out", "progress")  # where a run writes and whether it shows a bar do not change what it computes
# changes the floats' last bits, not what is computed: a finished run is reused at another count
EXECUTION = ("threads",)


def run_fingerprint(config, **sources) -> dict:
    """A training run's fingerprint: every config field but `out` and `progress` (thread counts as
    its execution), plus the fingerprints of what it reads (`sources`: scene sources, feature files,
    `init`: the planner it starts from, by its weights, in place of its path)."""
    fields = dataclasses.asdict(config)
    inputs = {
        k: v
        for k, v in fields.items()
        if k not in UNFINGERPRINTED + EXECUTION + (("init",) if "init" in sources else ())
    }
    return make_fingerprint(execution={k: fields[k] for k in EXECUTION if k in fields}, config=inputs, **sources)


def claim_run(folder: str | Path, fingerprint: dict, overwrite: bool = False) -> None:
    """Make `folder` this run's: empty -> record the fingerprint; a run of the same inputs (and,
    unfinished, the same code) -> keep it to resume or reuse; anything else -> `FingerprintMismatch`
    naming the differences, or, with `overwrite`, delete it and start over."""
    folder = Path(folder)
    if any((folder / name).exists() for name in RUN_FILES):
        if overwrite:  # only what a run writes: anything else in the folder stays
            for name in RUN_FILES:
                (folder / name).unlink(missing_ok=True)
            for name in RUN_FOLDERS:
                shutil.rmtree(folder / name, ignore_errors=True)
        else:
            check_fingerprint(
                read_fingerprint(folder), fingerprint, str(folder), finished=(folder / "summary.json").exists()
            )
    folder.mkdir(parents=True, exist_ok=True)
    if read_fingerprint(folder) is None:
        write_fingerprint(folder, fingerprint)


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

                self.writer = SummaryWriter(
                    str(self.folder / "tensorboard"), purge_step=resume_step + 1 if resume_step else None
                )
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
