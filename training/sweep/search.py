"""The ``search:`` section: an Optuna hyperparameter search whose trials are sweep cells.

The spec's ``train:`` section is the template of every trial (one algorithm, variant,
randomisation and hyperparameter set; its seeds are each trial's seeds) and is not run as a grid
itself. The driver asks the Optuna study for ``trials_at_once`` trials, runs each trial's cells
(one per seed, ``search/trial<N>-s<seed>`` under ``--out``) on the sweep's backend, and tells the
study the mean of ``metric`` over the seeds (a trial with a failed cell is told FAIL). The study
lives in an Optuna storage: by default the SQLite file ``search/optuna.db`` under ``--out``; a
database URL (``postgresql://user@host/db``) lets sweep drivers on several machines share one
study, each asking for trials until the study holds ``n_trials``. ``--resume`` reruns the
trials left RUNNING by an interrupted driver with their own parameters (finished cells are kept).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sma_gym._io import write_text
from training.cli import UsageError
from training.sweep.spec import Cell, Section, SpecError, SweepSpec

__all__ = ["SEARCH_FOLDER", "parse_search", "run_search"]

SEARCH_FOLDER = "search"
SEARCH_KEYS = (
    "n_trials",
    "metric",
    "direction",
    "storage",
    "study",
    "sampler",
    "seed",
    "trials_at_once",
    "space",
)
SAMPLERS = ("tpe", "random")


def _fail(where: str, value: Any, expected: str):
    raise SpecError(f"search.{where}: expected {expected}, got {value!r}")


def _dimension(name: str, spec: Any) -> dict[str, Any]:
    """One search dimension: ``{low, high, log?, int?}`` or ``{choices: [...]}``."""
    if not isinstance(spec, Mapping):
        _fail(
            f"space.{name}", spec, "{low: …, high: …} (optionally log: true, int: true) or {choices: [...]}"
        )
    if "choices" in spec:
        if set(spec) != {"choices"} or not isinstance(spec["choices"], list) or not spec["choices"]:
            _fail(f"space.{name}", spec, "{choices: [a non-empty list]} alone")
        return {"choices": list(spec["choices"])}
    if not set(spec) <= {"low", "high", "log", "int"} or not {"low", "high"} <= set(spec):
        _fail(f"space.{name}", spec, "keys low, high and optionally log, int")
    low, high = spec["low"], spec["high"]
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high))
    if not numbers or not low < high or (spec.get("log") and low <= 0):
        _fail(f"space.{name}", spec, "numbers low < high (low > 0 with log: true)")
    return {
        "low": low,
        "high": high,
        "log": bool(spec.get("log", False)),
        "int": bool(spec.get("int", False)),
    }


def parse_search(table: Any, sections: Sequence[Section]) -> dict[str, Any]:
    """The validated search settings; the ``train`` section among ``sections`` is the template."""
    if not isinstance(table, Mapping):
        _fail("", table, f"a mapping with keys among {', '.join(SEARCH_KEYS)}")
    unknown = [k for k in table if k not in SEARCH_KEYS]
    if unknown:
        raise SpecError(
            f"search: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"expected some of {', '.join(SEARCH_KEYS)}"
        )
    train = [s for s in sections if s.kind == "train"]
    if not train:
        raise SpecError("search: needs a train: section, the template of its trials")
    template = train[0]
    shapes = {tuple((k, v) for k, v in c.labels.items() if k != "seed") for c in template.cells}
    if len(shapes) != 1:
        raise SpecError(
            "search: the train: section must hold one algorithm, variant, randomize and hyperparams set"
        )
    n_trials, at_once = table.get("n_trials"), table.get("trials_at_once", 2)
    for key, value in (("n_trials", n_trials), ("trials_at_once", at_once)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            _fail(key, value, "an integer >= 1")
    metric = table.get("metric", "rmse_deg")
    if not isinstance(metric, str):
        _fail("metric", metric, "a metric name")
    direction = table.get("direction", "minimize")
    if direction not in ("minimize", "maximize"):
        _fail("direction", direction, "minimize or maximize")
    sampler = table.get("sampler", "tpe")
    if sampler not in SAMPLERS:
        _fail("sampler", sampler, f"one of {', '.join(SAMPLERS)}")
    storage = table.get("storage")
    if storage is not None and (not isinstance(storage, str) or "://" not in storage):
        _fail("storage", storage, "a database URL such as sqlite:///study.db or postgresql://user@host/db")
    space = table.get("space")
    if not isinstance(space, Mapping) or not space:
        _fail("space", space, "a mapping of hyperparameter -> {low, high} or {choices}")
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        _fail("seed", seed, "an integer >= 0")
    return {
        "n_trials": n_trials,
        "trials_at_once": at_once,
        "metric": metric,
        "direction": direction,
        "sampler": sampler,
        "seed": seed,
        "storage": storage,
        "study": table.get("study"),
        "space": {str(k): _dimension(str(k), v) for k, v in space.items()},
    }


def _distributions(space: Mapping[str, Mapping[str, Any]]):
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    out = {}
    for name, d in space.items():
        if "choices" in d:
            out[name] = CategoricalDistribution(d["choices"])
        elif d["int"]:
            out[name] = IntDistribution(int(d["low"]), int(d["high"]), log=d["log"])
        else:
            out[name] = FloatDistribution(float(d["low"]), float(d["high"]), log=d["log"])
    return out


def open_study(spec: SweepSpec, out: Path, resume: bool):
    """The Optuna study of ``spec`` (created, or loaded with ``resume`` or a shared URL)."""
    try:
        import optuna
    except ImportError:
        raise UsageError("the search: section needs Optuna: pip install -e '.[distributed]'") from None

    search = spec.search
    storage = search["storage"] or f"sqlite:///{out / SEARCH_FOLDER / 'optuna.db'}"
    (out / SEARCH_FOLDER).mkdir(parents=True, exist_ok=True)
    sampler = (
        optuna.samplers.TPESampler(seed=search["seed"])
        if search["sampler"] == "tpe"
        else optuna.samplers.RandomSampler(seed=search["seed"])
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=search["study"] or spec.name,
        storage=storage,
        direction=search["direction"],
        sampler=sampler,
        load_if_exists=True,
    )
    if study.trials and not resume and search["storage"] is None:
        raise UsageError(f"{storage} already holds the study {study.study_name}: continue it with --resume")
    return study


def trial_cells(spec: SweepSpec, number: int, params: Mapping[str, Any]) -> list[Cell]:
    """The cells of trial ``number``: the template's cells with ``params`` over its hyperparameters."""
    cells = []
    for c in spec.template.cells:
        config = {**c.config, "hyperparams": {**c.config["hyperparams"], **params}}
        labels = {**c.labels, "trial": number}
        cells.append(Cell(f"trial{number:04d}-s{c.labels['seed']}", "train", labels, config))
    return cells


def _value(records: Mapping[str, dict], cells: list[Cell], metric: str) -> float | None:
    """The mean of ``metric`` over the trial's cells, None if a cell failed or lacks it."""
    values = []
    for c in cells:
        r = records.get(c.name)
        if r is None or r["status"] != "ok" or not isinstance(r["metrics"].get(metric), (int, float)):
            return None
        values.append(float(r["metrics"][metric]))
    return sum(values) / len(values)


def run_search(spec: SweepSpec, out: Path, backend, resume: bool = False, emit=print) -> list[dict]:
    """Run the search on ``backend`` (entered) until the study holds ``n_trials`` trials; write
    ``search/trials.csv`` and ``search/trials.md`` (best first); return the trials' rows."""
    import optuna

    from training.sweep.engine import run_cells

    search = spec.search
    study = open_study(spec, out, resume)
    folder = out / SEARCH_FOLDER
    distributions = _distributions(search["space"])
    left_running = [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING] if resume else []
    while True:
        batch = [(t.number, t.params) for t in left_running]
        left_running = []
        room = search["n_trials"] - len(study.trials)
        for _ in range(min(search["trials_at_once"] - len(batch), room)):
            trial = study.ask(distributions)
            batch.append((trial.number, trial.params))
        if not batch:
            break
        emit(f"[search] trials {', '.join(str(n) for n, _ in batch)} of {search['n_trials']}")
        cells = {n: trial_cells(spec, n, p) for n, p in batch}
        records = run_cells([c for cs in cells.values() for c in cs], folder, backend, emit)
        for n, cs in cells.items():
            value = _value(records, cs, search["metric"])
            state = optuna.trial.TrialState.COMPLETE if value is not None else optuna.trial.TrialState.FAIL
            study.tell(n, value, state=state)
    return _write_trials(study, folder, search)


def _write_trials(study, folder: Path, search: Mapping[str, Any]) -> list[dict]:
    names = list(search["space"])
    rows = [
        {"trial": t.number, "state": t.state.name, "value": t.value, **{k: t.params.get(k) for k in names}}
        for t in study.trials
    ]
    done = sorted(
        (r for r in rows if r["value"] is not None),
        key=lambda r: r["value"],
        reverse=search["direction"] == "maximize",
    )
    rows = done + [r for r in rows if r["value"] is None]
    head = ["trial", "state", search["metric"], *names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += [
        "| " + " | ".join(str(r[k] if k != search["metric"] else r["value"]) for k in head) + " |"
        for r in rows
    ]
    write_text(folder / "trials.md", "\n".join(lines) + "\n")
    csv_rows = [",".join(head)] + [
        ",".join(json.dumps(r[k] if k != search["metric"] else r["value"]) for k in head) for r in rows
    ]
    write_text(folder / "trials.csv", "\n".join(csv_rows) + "\n")
    return rows
