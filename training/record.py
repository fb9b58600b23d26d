"""``sma-gym record``: log one run of the simulated arm as the CSV that ``sma-gym identify`` reads.

A controller or saved policy by its benchmark name (``--controller lqr``, ``rl-<policy>``) on a
benchmark scenario (``--scenario``), built and run as ``sma-gym benchmark`` builds and runs it
(`training.benchmark.build_controller`, `training.benchmark.run_scenario`), or an open-loop
voltage profile (``--voltage FILE.csv`` with ``time_s, voltage_V``, e.g. the one ``sma-gym
identify --design-experiment`` writes) on ``SMAArm-v0``. One row per control period
(`sma_gym.identification.LOG_COLUMNS`): ``time_s``, ``voltage_V``, ``theta_rad`` (the measured
angle, with its sensor noise), with ``--resistance`` the measured wire resistance
``resistance_Ohm`` (open loop), the true state ``true_theta_rad, omega_rad_s, T_C, sigma_Pa,
xi``, and for a scenario ``reference_rad``. ``--model PARAMS.json`` designs a classic law and
its EKF-UI on that model instead of the nominal one (e.g. the fit of ``sma-gym identify``).
The plant (``--plant`` overrides, or one drawn with ``--randomize``) is written beside the CSV
as ``<name>.plant.json``, a JSON object of its fields that differ from the defaults (what
``--plant`` and ``gym.make(..., params=...)`` read). ``--minari ID`` also writes the run as a
Minari dataset (the ``minari`` extra: ``pip install 'sma-gym[minari]'``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from training.cli import UsageError, names, nonnegative_int, positive_float

HELP = "record one simulated run (a controller on a scenario, or an open-loop voltage CSV) as a CSV log"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="the CSV log to write")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--controller", help="a controller (lqr, pid, …) or saved policy (rl-<name>) by name")
    source.add_argument("--voltage", type=Path, help="an open-loop profile: a CSV with time_s, voltage_V")
    parser.add_argument(
        "--scenario", default="staircase", help="with --controller: the scenario (default staircase)"
    )
    parser.add_argument(
        "--seed", type=nonnegative_int, default=0, help="seed of the scenario, noise and draw"
    )
    parser.add_argument("--plant", type=Path, help="a JSON object of SMAArmParams fields: the simulated arm")
    parser.add_argument(
        "--randomize",
        help="comma-separated fields to draw uniformly within ±--spread of the plant's, from --seed",
    )
    parser.add_argument("--spread", type=positive_float, default=0.2, help="with --randomize (default 0.2)")
    parser.add_argument(
        "--noise-std", type=float, default=None, help="angle sensor noise (rad; default the scenario's, 1e-3)"
    )
    parser.add_argument(
        "--resistance", action="store_true", help="with --voltage: log the measured resistance"
    )
    parser.add_argument("--no-guard", action="store_true", help="with --controller: run the law bare")
    parser.add_argument(
        "--minari",
        metavar="DATASET_ID",
        help="also write the run as a Minari dataset (e.g. sma-gym/staircase-lqr-v0; needs minari[create])",
    )
    parser.add_argument(
        "--model",
        type=Path,
        help="with a classic --controller: a JSON object of SMAArmParams fields that the law and its "
        "EKF-UI are designed on (default the nominal model; e.g. the params.json of sma-gym identify)",
    )


def read_plant(path: Path | None) -> dict[str, float]:
    """The field overrides of a plant JSON file (an object of SMAArmParams fields), validated."""
    if path is None:
        return {}
    from sma_gym.params import as_params

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        as_params(data)
    except OSError as exc:
        raise UsageError(f"{path}: cannot read it ({exc.strerror or exc})") from exc
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise UsageError(f"{path}: not a JSON object of SMAArmParams fields: {exc}") from exc
    return {k: float(v) for k, v in data.items()}


def plant_overrides(params) -> dict[str, float]:
    """{field: value} of the fields of ``params`` that differ from the defaults."""
    import dataclasses

    from sma_gym.params import SMAArmParams

    default = SMAArmParams()
    fields = [f.name for f in dataclasses.fields(params)]
    return {f: getattr(params, f) for f in fields if getattr(params, f) != getattr(default, f)}


def drawn_plant(overrides: dict, fields: str | None, spread: float, seed: int) -> dict[str, float]:
    """``overrides`` with each of ``fields`` (comma-separated) drawn within ±``spread`` of its
    value from ``seed`` (`sma_gym.identification.draw_plant`), as overrides of the defaults."""
    if fields is None:
        return overrides
    import dataclasses

    from sma_gym.identification import draw_plant
    from sma_gym.params import SMAArmParams

    picked = names(fields, [f.name for f in dataclasses.fields(SMAArmParams)], "--randomize field")
    if not spread < 1:
        raise UsageError(f"--spread must be below 1, got {spread}")
    return plant_overrides(draw_plant(picked, spread, seed, SMAArmParams(**overrides)))


def _recorder(env, resistance: bool):
    """``env`` in a wrapper that keeps each step's measured angle (and resistance)."""
    import gymnasium as gym

    class Recorder(gym.Wrapper):
        def __init__(self) -> None:
            super().__init__(env)
            self.resistance = resistance
            self.measured: list[float] = []
            self.measured_resistance: list[float] = []

        def reset(self, *, seed=None, options=None):
            self.measured.clear()
            self.measured_resistance.clear()
            inner = getattr(self.env, "pending_options", None)
            if inner is None:
                return self.env.reset(seed=seed, options=options)
            inner.pending = options
            return self.env.reset(seed=seed)

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            # the estimated env puts its estimate in the observation and the measurement in info
            self.measured.append(float(info.get("measured_angle", obs[0])))
            if self.resistance:
                self.measured_resistance.append(float(obs[2]))
            return obs, reward, terminated, truncated, info

    return Recorder()


class VoltageProfile:
    """An open-loop "controller": ``voltage[k]`` (V) at step k."""

    def __init__(self, voltage: np.ndarray) -> None:
        self.voltage = np.asarray(voltage, dtype=np.float64)
        self._k = 0

    def reset(self, seed=None) -> None:
        self._k = 0

    def act(self, observation, info):
        v = self.voltage[min(self._k, self.voltage.size - 1)]
        self._k += 1
        return np.array([v])


def _minari(dataset_id: str | None):
    """The minari module for ``--minari`` (None without it), after checking that it imports and
    that no local dataset has that id."""
    if dataset_id is None:
        return None
    try:
        import minari
    except ImportError as exc:
        raise UsageError(
            f"--minari needs the minari package ({exc}); install it with pip install 'sma-gym[minari]'"
        ) from exc
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except (TypeError, ValueError) as exc:
        raise UsageError(
            f"--minari {dataset_id!r}: expected an id namespace/name-vN, e.g. sma-gym/arm-v0"
        ) from exc
    if dataset_id in minari.list_local_datasets():
        raise UsageError(
            f"--minari {dataset_id}: a local Minari dataset of that id exists; choose another id"
        )
    return minari


def _collector(env, args):
    """``env`` in a `minari.DataCollector` with ``--minari`` (actions in float64 volts), else itself.

    Minari stores the reset options as attributes, which a reference profile is not: the options
    pass beside the collector, to a wrapper under it (``pending_options``)."""
    if args.minari is None:
        return env
    import gymnasium as gym
    import minari
    from gymnasium import spaces

    class Options(gym.Wrapper):
        pending: dict | None = None

        def reset(self, *, seed=None, options=None):
            return self.env.reset(seed=seed, options=self.pending)

    space = env.action_space
    volts = spaces.Box(space.low.astype(np.float64), space.high.astype(np.float64), dtype=np.float64)
    collector = minari.DataCollector(Options(env), record_infos=False, action_space=volts)
    collector.pending_options = collector.env
    return collector


def _open_loop(args, plant: dict):
    from controllers.policy import make_env
    from sma_gym.identification import LogError, read_voltage_profile
    from sma_gym.params import SMAArmParams
    from training.runner import run_episode

    try:
        _, voltage, dt = read_voltage_profile(args.voltage, SMAArmParams(**plant))
    except LogError as exc:
        raise UsageError(str(exc)) from exc
    noise = 1e-3 if args.noise_std is None else args.noise_std
    try:
        env = make_env(
            "sma_gym:SMAArm-v0", params=plant, dt=dt, task="hold", episode_seconds=voltage.size * dt,
            measurement_noise_std=noise, terminate_on_over_temperature=False,
            observe_resistance=args.resistance,
        )  # fmt: skip
    except ValueError as exc:
        raise UsageError(f"{args.voltage}: {exc}") from exc
    recorder = _recorder(_collector(env, args), args.resistance)
    traj = run_episode(recorder, VoltageProfile(voltage), args.seed)
    return traj, recorder, {}


def _closed_loop(args, plant: dict):
    from training import benchmark
    from training.scenarios import scenario_names

    scenario_name = names(args.scenario, scenario_names(), "scenario")
    picked = names(args.controller, [*benchmark.CLASSIC, *benchmark.policy_folders()], "controller")
    if len(scenario_name) != 1 or len(picked) != 1:
        raise UsageError(
            f"record runs one controller on one scenario, got {args.controller!r} on {args.scenario!r}"
        )
    guard = not args.no_guard
    job = benchmark.Job(
        args.controller, scenario_name[0], args.seed, plant=tuple(sorted(plant.items())), guard=guard
    )
    scenario = benchmark.job_scenario(job)
    if args.noise_std is not None:
        import dataclasses

        scenario = dataclasses.replace(scenario, noise_std=args.noise_std)
    if args.model is None:
        controller, env = benchmark.build_controller(args.controller, scenario, None, guard)
    else:  # the classic law and its EKF-UI designed on the model, as the benchmark does on the nominal one
        if args.controller not in benchmark.CLASSIC:
            raise UsageError(
                f"--model designs a classic controller ({', '.join(benchmark.CLASSIC)}), "
                f"not {args.controller}"
            )
        from controllers.guard import DEFAULT_GUARD
        from sma_gym.env import SMAArmEnv
        from sma_gym.params import SMAArmParams

        model = SMAArmParams(**read_plant(args.model))
        build = benchmark.classic_builders()[args.controller]
        controller = build(SMAArmEnv(params=model), guard=DEFAULT_GUARD if guard else None)
        env = benchmark.make_env(scenario, observer_params=model)
    recorder = _recorder(_collector(env, args), False)
    metrics, traj = benchmark.run_scenario(controller, scenario, recorder, seed=args.seed)
    line = f"  tracking RMSE {metrics['rmse_deg']:.2f}°"
    if "observer_rmse_T_C" in metrics:
        line += f", observer T RMSE {metrics['observer_rmse_T_C']:.2f} °C"
    print(f"{line}, {metrics['status']}")
    return traj, recorder, {"reference_rad": traj.reference}


def run(args: argparse.Namespace) -> int:
    from sma_gym._io import write_text
    from sma_gym.identification import TRUE_COLUMNS, write_columns

    if args.resistance and args.voltage is None:
        raise UsageError("--resistance is logged on open-loop runs only (with --voltage)")
    minari = _minari(args.minari)
    plant = drawn_plant(read_plant(args.plant), args.randomize, args.spread, args.seed)
    what = (
        f"{args.controller} on {args.scenario}" if args.voltage is None else f"open loop from {args.voltage}"
    )
    shown = ", ".join(f"{k}={v:.6g}" for k, v in sorted(plant.items())) or "the defaults"
    print(f"sma-gym record: {what}, seed {args.seed}, plant {shown}")
    traj, recorder, extra = _open_loop(args, plant) if args.voltage is not None else _closed_loop(args, plant)
    if minari is not None:
        import warnings

        try:
            with warnings.catch_warnings():  # its advice to name an author, a permalink and an eval env
                warnings.simplefilter("ignore", UserWarning)
                dataset = recorder.env.create_dataset(
                    args.minari, algorithm_name=what, author="sma-gym record",
                    description=f"sma-gym record: {what}, seed {args.seed}, plant {shown}",
                )  # fmt: skip
        except ValueError as exc:
            raise UsageError(f"--minari {args.minari}: {exc}") from exc
        print(
            f"  Minari dataset {args.minari}: {dataset.total_episodes} episode, {dataset.total_steps} steps"
        )
    recorder.close()
    columns = {"time_s": traj.time, "voltage_V": traj.voltage, "theta_rad": np.array(recorder.measured)}
    if recorder.resistance:
        columns["resistance_Ohm"] = np.array(recorder.measured_resistance)
    columns.update(zip(TRUE_COLUMNS, traj.state.T, strict=True))
    columns.update(extra)
    write_columns(args.out, columns)
    plant_file = args.out.with_name(args.out.stem + ".plant.json")
    write_text(plant_file, json.dumps(plant, indent=2, sort_keys=True) + "\n")
    print(f"  {len(traj)} rows, peak T {traj.T.max():.1f} °C: {args.out} (plant: {plant_file})")
    return 0
