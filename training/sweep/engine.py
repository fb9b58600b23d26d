"""Running a sweep's cells: which are left, where they run, what is kept, how far it has got.

The sweep folder (``--out``) holds ``sweep.json`` (the spec's cells) and one folder per cell. A
cell is finished when its ``metrics.json`` exists: the record the worker returned, written by
the driver to a temporary name and renamed, so it is whole or absent. A failed cell gets
``error.json`` instead (its error and traceback) and runs again on the next ``--resume``.

Two backends run the cells and hand each record to the same ``on_done``: `SerialBackend` (one
after another in this process, no Ray) and `RayBackend` (one Ray task per cell, ``num_cpus=1``,
on an embedded local instance or, with an address, on a running cluster; a task whose worker
dies is retried and its cell continues from its last checkpoint).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from sma_gym._io import write_text
from training.cli import UsageError
from training.sweep.cells import execute_cell
from training.sweep.spec import Cell, SweepSpec

__all__ = [
    "ERROR_FILE",
    "RECORD_FILE",
    "Progress",
    "RayBackend",
    "SerialBackend",
    "finished_record",
    "prepare_out",
    "run_cells",
]

RECORD_FILE = "metrics.json"
ERROR_FILE = "error.json"
SWEEP_FILE = "sweep.json"
INSTALL_HINT = "pip install -e '.[distributed]'"
TICK_SECONDS = 10.0  # a progress line at least this often while cells run
DEFAULT_RETRIES = 3  # Ray re-runs of a task whose worker died


def finished_record(out: Path, cell: Cell) -> dict[str, Any] | None:
    """The record of ``cell`` if it finished in ``out``, else None. A record of the same name
    but another configuration (the spec changed) raises `UsageError`."""
    path = out / cell.name / RECORD_FILE
    if not path.is_file():
        return None
    record = json.loads(path.read_text())
    if record["cell"]["config"] != json.loads(json.dumps(dict(cell.config))):
        raise UsageError(
            f"{path} was run with another configuration than the spec's cell {cell.name}: "
            f"choose another --out, or remove that cell's folder to run it again"
        )
    return record


def prepare_out(out: Path, spec: SweepSpec, resume: bool) -> None:
    """Make ``out`` ready: a fresh sweep needs a folder without finished cells (``--resume``
    continues one); ``sweep.json`` records the spec's cells."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file")
    done = [c.name for c in spec.cells if (out / c.name / RECORD_FILE).is_file()]
    if done and not resume:
        raise UsageError(
            f"{out} already holds {len(done)} finished cells of a sweep (e.g. {done[0]}): continue it with "
            f"--resume or choose another --out"
        )
    payload = {"name": spec.name, "cells": [c.as_dict() for c in spec.cells]}
    write_text(out / SWEEP_FILE, json.dumps(payload, indent=1) + "\n")


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """Counts of done / running / failed cells, elapsed time and an estimate of the time left
    (the mean wall time per finished cell of this run, times the cells left); ``emit`` prints."""

    def __init__(self, total: int, skipped: int, emit: Callable[[str], None] = print, clock=time.monotonic):
        self.total, self.skipped, self.emit, self.clock = total, skipped, emit, clock
        self.t0 = clock()
        self.done = self.failed = self.running = 0
        self.capacity: int | None = None  # cells that can run at once (the rest wait in a queue)
        self.last_line = self.t0

    def started(self, n: int = 1) -> None:
        self.running += n

    def finished(self, name: str, record: dict[str, Any]) -> None:
        self.running = max(self.running - 1, 0)
        info = record.get("info", {})
        if record["status"] == "ok":
            self.done += 1
            self.emit(
                f"  ok      {name}  ({info.get('wall_s', 0.0):.1f} s, attempt {info.get('attempt', 1)})"
            )
        else:
            self.failed += 1
            self.emit(f"  FAILED  {name}: {record['error']}")
        self.line()

    def line(self) -> str:
        now = self.clock()
        elapsed, ended = now - self.t0, self.done + self.failed
        left = self.total - self.skipped - ended
        eta = _clock(elapsed / ended * left) if ended else "–"
        running = self.running if self.capacity is None else min(self.running, self.capacity)
        queued = f", {self.running - running} queued" if running < self.running else ""
        text = (
            f"[sweep] {self.skipped + self.done}/{self.total} done, {running} running{queued}, "
            f"{self.failed} failed; elapsed {_clock(elapsed)}, ETA {eta}"
        )
        self.last_line = now
        self.emit(text)
        return text

    def tick(self) -> None:
        if self.clock() - self.last_line >= TICK_SECONDS:
            self.line()


class SerialBackend:
    """Cells one after another in this process (no Ray)."""

    description = "serially in this process"

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def run(self, jobs: Iterable[tuple[Cell, Path]], on_done, progress: Progress) -> None:
        for cell, folder in jobs:
            progress.started()
            on_done(cell, execute_cell(cell.as_dict(), str(folder)))


def import_ray():
    """The ``ray`` module, or `UsageError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise UsageError(
            f"Ray is not installed: {INSTALL_HINT} (or run the cells here with --serial)"
        ) from None
    return ray


class RayBackend:
    """One Ray task per cell (``num_cpus=1``, up to ``max_retries`` re-runs when its worker dies).

    ``address``: a running cluster to join (None: start an embedded local instance with
    ``max_concurrent`` CPUs, default all, on the loopback address). ``max_concurrent``: cells in
    flight at once (None: as many as there are cells; Ray queues what the cluster cannot run)."""

    def __init__(
        self,
        address: str | None = None,
        max_concurrent: int | None = None,
        max_retries: int = DEFAULT_RETRIES,
    ):
        self.address, self.max_concurrent, self.max_retries = address, max_concurrent, max_retries
        self.description = (
            f"on the Ray cluster at {address}" if address else "on an embedded local Ray instance"
        )
        # Ray reads these when it is imported: set them first
        if address is None:  # the embedded instance talks over the loopback only
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        else:  # Ray sends its token to an explicit address only in token mode
            os.environ.setdefault("RAY_AUTH_MODE", "token")

    def __enter__(self):
        ray = import_ray()
        kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
        if self.address is None:
            kwargs["num_cpus"] = self.max_concurrent or os.cpu_count()
        else:
            kwargs = {"address": self.address, "log_to_driver": False}
        try:
            ray.init(**kwargs)
        except (ConnectionError, ValueError, RuntimeError, ray.exceptions.AuthenticationError) as exc:
            where = f"the Ray cluster at {self.address}" if self.address else "a local Ray instance"
            token = (
                " (the head's auth token: ~/.ray/auth_token or RAY_AUTH_TOKEN_PATH)" if self.address else ""
            )
            raise UsageError(f"cannot start or join {where}{token}: {exc}") from exc
        self.ray = ray
        self.task = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(execute_cell)
        return self

    def __exit__(self, *exc) -> None:
        self.ray.shutdown()

    def run(self, jobs: Iterable[tuple[Cell, Path]], on_done, progress: Progress) -> None:
        ray = self.ray
        waiting, in_flight = deque(jobs), {}
        limit = self.max_concurrent or max(len(waiting), 1)
        progress.capacity = int(ray.cluster_resources().get("CPU", limit))
        try:
            while waiting or in_flight:
                while waiting and len(in_flight) < limit:
                    cell, folder = waiting.popleft()
                    in_flight[self.task.remote(cell.as_dict(), str(folder))] = cell
                    progress.started()
                ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=TICK_SECONDS)
                if not ready:
                    progress.tick()
                for ref in ready:
                    cell = in_flight.pop(ref)
                    try:
                        record = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died more than max_retries times
                        record = {
                            "status": "failed",
                            "error": f"{type(exc).__name__}: {exc}",
                            "traceback": "",
                            "info": {},
                        }
                    on_done(cell, record)
        except KeyboardInterrupt:
            for ref in in_flight:
                ray.cancel(ref, force=True)
            raise


def _store(out: Path, cell: Cell, record: dict[str, Any]) -> None:
    """Write ``record`` as the cell's ``metrics.json`` (or, failed, ``error.json``)."""
    folder = out / cell.name
    payload = {"cell": cell.as_dict(), **record}
    if record["status"] == "ok":
        write_text(folder / RECORD_FILE, json.dumps(payload, indent=1, allow_nan=False) + "\n")
        (folder / ERROR_FILE).unlink(missing_ok=True)
    else:
        write_text(folder / ERROR_FILE, json.dumps(payload, indent=1) + "\n")


def run_cells(
    cells: Iterable[Cell], out: Path, backend, emit: Callable[[str], None] = print
) -> dict[str, dict[str, Any]]:
    """Run the unfinished ``cells`` in ``out`` on ``backend`` (entered); return every cell's
    record by name (finished before or now; failed ones with their error)."""
    cells = list(cells)
    out = out.resolve()
    records = {c.name: r for c in cells if (r := finished_record(out, c)) is not None}
    todo = [(c, out / c.name) for c in cells if c.name not in records]
    progress = Progress(len(cells), len(cells) - len(todo), emit)
    if not todo:
        return records

    def on_done(cell: Cell, record: dict[str, Any]) -> None:
        _store(out, cell, record)
        records[cell.name] = record
        progress.finished(cell.name, record)

    emit(f"[sweep] {len(todo)} cells to run {backend.description} ({len(records)} already finished)")
    try:
        backend.run(todo, on_done, progress)
    except KeyboardInterrupt:
        print(
            f"\n[sweep] interrupted: {len(records)} finished cells kept in {out}; continue with --resume",
            file=sys.stderr,
        )
        raise
    return records
