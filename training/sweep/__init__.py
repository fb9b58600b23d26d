"""``sma-gym sweep SPEC.yml``: a grid of training or evaluation cells, on Ray or serially.

`training.sweep.spec` reads the spec into cells, `training.sweep.cells` runs one cell (the Ray
task), `training.sweep.engine` runs the cells that are left (embedded local Ray, a cluster with
``--address``, or ``--serial``), `training.sweep.aggregate` writes the tables and plots and
`training.sweep.search` the Optuna search of a ``search:`` section. See docs/sweeps.md. Ray is
imported only inside `run`, and only when cells are left to run (``pip install -e '.[distributed]'``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from training.cli import UsageError, positive_int

HELP = "run a sweep (YAML grid of training or evaluation cells) on Ray, locally or on a cluster"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC.yml", help="the sweep spec (see sweeps/*.yml)")
    parser.add_argument(
        "--address",
        help="join the running Ray cluster at this address (host:port); default: embedded local Ray",
    )
    parser.add_argument("--out", type=Path, help="sweep folder (default results/sweeps/<spec name>)")
    parser.add_argument("--resume", action="store_true", help="skip finished cells, run the rest")
    parser.add_argument(
        "--max-concurrent",
        type=positive_int,
        metavar="N",
        help="cells in flight at once (default: all CPUs)",
    )
    parser.add_argument("--serial", action="store_true", help="no Ray: run the cells one after another here")
    parser.add_argument("--no-plots", action="store_true", help="tables only")


def make_backend(args: argparse.Namespace):
    """The backend the flags ask for (not yet entered)."""
    from training.sweep.engine import RayBackend, SerialBackend, import_ray

    if args.serial:
        if args.address or args.max_concurrent:
            raise UsageError("--serial runs here, one cell at a time: drop --address and --max-concurrent")
        return SerialBackend()
    backend = RayBackend(args.address, args.max_concurrent)
    import_ray()  # a missing Ray is a usage error before any work
    return backend


def run(args: argparse.Namespace) -> int:
    from training.sweep.aggregate import write_tables
    from training.sweep.engine import finished_record, prepare_out, run_cells
    from training.sweep.spec import load_spec

    spec = load_spec(args.spec)
    out = (args.out or Path("results") / "sweeps" / spec.name).resolve()
    backend = make_backend(args)
    prepare_out(out, spec, args.resume)
    t0 = time.perf_counter()
    todo = [c for c in spec.cells if finished_record(out, c) is None]
    print(f"sma-gym sweep {spec.name}: {len(spec.cells)} cells, {len(todo)} to run; folder {out}")
    records = {}
    if todo or spec.search:
        with backend:
            records = run_cells(spec.cells, out, backend)
            if spec.search:
                from training.sweep.search import run_search

                trials = run_search(spec, out, backend, resume=args.resume)
                best = trials[0] if trials and trials[0]["value"] is not None else None
                print(f"search: {len(trials)} trials; best {best} (all in {out}/search/trials.md)")
    else:
        records = {c.name: finished_record(out, c) for c in spec.cells}
    md = write_tables(spec, records, out, plots=not args.no_plots)
    print()
    print(md)
    failed = [n for n, r in records.items() if r["status"] != "ok"]
    print(
        f"{len(spec.cells) - len(failed)} of {len(spec.cells)} cells finished, {len(failed)} failed, "
        f"in {time.perf_counter() - t0:.1f} s; tables in {out}/summary.md"
    )
    for name in failed:
        print(f"  failed: {name}: {records[name]['error']} (traceback in {out / name / 'error.json'})")
    return 1 if failed else 0
