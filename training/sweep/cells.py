"""What a worker does with one cell: run it in its folder and return its record.

`execute_cell` is the one entry point (a Ray task or a plain call): it notes the attempt in the
cell folder (``attempts.json``: worker pid and host per attempt, which a test uses to kill the
worker), runs the cell on one torch thread and returns ``{"status": "ok", "metrics": …,
"info": …}`` or ``{"status": "failed", "error": …, "traceback": …}``: a failing cell never
raises (Ctrl-C and a dying worker do). ``metrics`` holds only what the seed fixes, so a cell
gives the same metrics whichever worker runs it; wall times and attempts go to ``info``.

An evaluation cell runs one controller through one benchmark scenario (``training.benchmark``)
on its plant: the scenario's plant with the cell's overrides, drawn from the cell's box per seed
when it has ``randomize``. A training cell trains with ``training.train`` into ``<cell>/run/``
(resuming from ``run/checkpoints/last.json`` when an earlier attempt left one) and evaluates the
run's best policy on held-out episodes of the evaluation task.
"""

from __future__ import annotations

import json
import os
import socket
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sma_gym._io import write_text

__all__ = ["ATTEMPTS_FILE", "execute_cell", "run_evaluate_cell", "run_train_cell"]

ATTEMPTS_FILE = "attempts.json"
RUN_FOLDER = "run"
SIM_DT = 0.001  # s, the env's default RK4 step: the rejection sampler checks integrability at it


def _note_attempt(folder: Path) -> int:
    """Append this process to ``attempts.json``; return the attempt's number (1, 2, …)."""
    path = folder / ATTEMPTS_FILE
    attempts = json.loads(path.read_text()) if path.is_file() else []
    attempts.append({"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()})
    write_text(path, json.dumps(attempts, indent=1) + "\n")
    return len(attempts)


def _finite(x: Any) -> Any:
    """``x`` as JSON: numpy numbers as floats, ±inf as "inf"/"-inf" (`training.benchmark._jsonable`)."""
    from training.benchmark import _jsonable

    return _jsonable(x)


def drawn_plant(box: Mapping[str, Any], seed: int) -> dict[str, float]:
    """The fields of ``box`` ({field: [low, high]}) drawn around the nominal plant from ``seed``,
    by the env's bounded rejection sampling (`sma_gym.randomization.draw_params`): one Monte
    Carlo plant per seed."""
    import numpy as np

    from sma_gym.env import REFERENCE_MARGIN_RAD
    from sma_gym.randomization import check_randomize, draw_params
    from training.benchmark import nominal_params

    nominal = nominal_params()
    checked = check_randomize(dict(box), nominal, SIM_DT, REFERENCE_MARGIN_RAD)
    params, _ = draw_params(nominal, checked, SIM_DT, REFERENCE_MARGIN_RAD, np.random.default_rng(seed))
    return {name: float(getattr(params, name)) for name in checked}


def run_evaluate_cell(config: Mapping[str, Any], folder: Path) -> tuple[dict, dict]:
    """(metrics, info) of an evaluation cell: ``config`` holds controller, plant (overrides and
    an optional ``randomize`` box, see `drawn_plant`), scenario, seed and scale."""
    import dataclasses

    from training import benchmark

    job = benchmark.Job(config["controller"], config["scenario"], int(config["seed"]), float(config["scale"]))
    plant = dict(config["plant"])
    box = plant.pop("randomize", None)
    if box:
        plant.update(drawn_plant(box, job.seed))
    scenario = benchmark.job_scenario(job)
    scenario = dataclasses.replace(scenario, plant={**scenario.plant, **plant})
    controller, env = benchmark.build_controller(job.controller, scenario)
    _, metrics, _ = benchmark.timed_run(job, scenario, controller, env)
    info = {"wall_s": metrics.pop("wall_s")}
    return _finite(metrics), info


def _train_config(config: Mapping[str, Any], run: Path):
    from training.train import TrainConfig

    return TrainConfig(
        algo=config["algo"],
        out=run,
        env_id=config["env"],
        env_kwargs=config["env_kwargs"],
        obs_wrapper=config["obs_wrapper"],
        hyperparams=config["hyperparams"],
        n_timesteps=config["n_timesteps"],
        seed=int(config["seed"]),
        eval_freq=config["eval_freq"],
        eval_episodes=config["eval_episodes"],
        checkpoint_freq=config["checkpoint_freq"],
        progress_bar=False,
        command=f"sma-gym sweep cell {run.parent.name}",
    )


def run_train_cell(config: Mapping[str, Any], folder: Path) -> tuple[dict, dict]:
    """(metrics, info) of a training cell: train (or continue) in ``folder/run``, then evaluate
    its best policy on ``config["evaluation"]``'s task and seeds (means over the episodes; peak T
    the highest; ``episodes_over_T_max`` a count)."""
    import numpy as np

    from training.evaluate import evaluate_folder
    from training.rl_common import remove_folder
    from training.train import train

    run = folder / RUN_FOLDER
    resume = (run / "checkpoints" / "last.json").is_file()
    resumed_from = (
        json.loads((run / "checkpoints" / "last.json").read_text())["num_timesteps"] if resume else 0
    )
    if not resume and run.exists():  # an attempt that died before its first checkpoint
        remove_folder(run)
    t0 = time.perf_counter()
    result = train(_train_config(config, run), resume=resume)
    if result.interrupted:
        raise KeyboardInterrupt
    train_s = time.perf_counter() - t0
    evaluation = config["evaluation"]
    summaries = evaluate_folder(
        run / "best", list(evaluation["seeds"]), evaluation["task"], evaluation["env_kwargs"]
    )
    metrics = {
        "timesteps": int(result.num_timesteps),
        "best_eval_return": float(result.best_mean_reward),
        "rmse_deg": float(np.mean([m.rmse_deg for m in summaries])),
        "energy_J": float(np.mean([m.energy_J for m in summaries])),
        "peak_T_C": float(max(m.peak_T_C for m in summaries)),
        "episodes_over_T_max": int(sum(m.over_temperature for m in summaries)),
        "mean_return": float(np.mean([m.episode_return for m in summaries])),
    }
    info = {
        "train_s": round(train_s, 2),
        "resumed_from_timesteps": int(resumed_from),
        "policy": f"{RUN_FOLDER}/best",
    }
    return _finite(metrics), info


RUNNERS = {"evaluate": run_evaluate_cell, "train": run_train_cell}


def execute_cell(cell: Mapping[str, Any], folder: str) -> dict[str, Any]:
    """Run ``cell`` (`training.sweep.spec.Cell.as_dict`) in ``folder`` (absolute); its record."""
    folder_path = Path(folder)
    folder_path.mkdir(parents=True, exist_ok=True)
    attempt = _note_attempt(folder_path)
    t0 = time.perf_counter()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # evaluation cells of classic controllers need no torch
        pass
    try:
        metrics, info = RUNNERS[cell["kind"]](cell["config"], folder_path)
    except Exception as exc:  # a failing cell is reported, the others go on
        return {
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "info": {"attempt": attempt, "wall_s": round(time.perf_counter() - t0, 2)},
        }
    info.update(attempt=attempt, wall_s=round(time.perf_counter() - t0, 2), host=socket.gethostname())
    return {"status": "ok", "metrics": metrics, "info": info}
