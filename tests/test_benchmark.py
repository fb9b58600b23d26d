"""The benchmark runner: metrics on known signals, parallel = serial, outputs, CLI."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from training.benchmark import CLASSIC, Job, _run_job, designed_controller, run_benchmark, write_outputs
from training.metrics import EpisodeSummary, episode_metrics, step_response
from training.runner import Trajectory
from training.scenarios import make_scenario, scenario_names


def hand_made_trajectory() -> Trajectory:
    """100 steps of 10 ms: θ 2° above θ_ref for 50 steps, then 1° below; 2 V for the first 25
    steps, then 0 V; T 110 °C over steps 10–39, else 50 °C; σ 300 MPa over steps 60–79, else
    100 MPa; rewards 0.5 each; the estimate 0.1° / 2 °C / 3 MPa off."""
    n = 100
    time = np.arange(1, n + 1) * 0.01
    reference = np.full(n, 0.3)
    theta = reference + np.radians(np.where(np.arange(n) < 50, 2.0, -1.0))
    voltage = np.where(np.arange(n) < 25, 2.0, 0.0)
    T = np.where((np.arange(n) >= 10) & (np.arange(n) < 40), 110.0, 50.0)
    sigma = np.where((np.arange(n) >= 60) & (np.arange(n) < 80), 300e6, 100e6)
    state = np.column_stack([theta, np.zeros(n), T, sigma, np.zeros(n)])
    estimate = state + np.array([np.radians(0.1), 0.0, 2.0, 3e6, 0.0])
    return Trajectory(time, reference, voltage, state, np.full(n, 0.5), estimate)


def test_metrics_of_a_hand_made_trajectory():
    """Every figure worked out by hand: R = 8 Ω, T_max = 100 °C, σ_max = 200 MPa, dt = 10 ms."""
    traj = hand_made_trajectory()
    m = episode_metrics(traj, (), resistance=8.0, T_max=100.0, sigma_max=200e6, dt=0.01)
    assert m["rmse_deg"] == pytest.approx(math.sqrt((50 * 4 + 50 * 1) / 100))
    assert m["iae_deg_s"] == pytest.approx((50 * 2 + 50 * 1) * 0.01)  # 1.5 °·s
    assert m["energy_J"] == pytest.approx(25 * 2.0**2 / 8.0 * 0.01)  # 0.125 J
    assert m["peak_T_C"] == 110.0 and m["max_abs_error_deg"] == pytest.approx(2.0)
    assert m["time_over_T_max_s"] == pytest.approx(0.30)
    assert m["time_over_sigma_max_s"] == pytest.approx(0.20)
    assert m["observer_rmse_theta_deg"] == pytest.approx(0.1)
    assert m["observer_rmse_T_C"] == pytest.approx(2.0) and m["observer_rmse_sigma_MPa"] == pytest.approx(3.0)
    assert "overshoot_deg" not in m  # no steps given
    assert m["rmse_reachable_deg"] is None  # no steady range given
    # the reference 0.3 rad clipped to a top 1° below it: the error is 3° then 0°, no longer 2° and −1°
    top = 0.3 - math.radians(1.0)
    clipped = episode_metrics(traj, (), 8.0, 100.0, 200e6, 0.01, steady=(-0.35, top))
    assert clipped["rmse_reachable_deg"] == pytest.approx(math.sqrt(50 * 9 / 100))
    assert clipped["rmse_deg"] == m["rmse_deg"]
    params = SimpleNamespace(resistance=8.0, T_max=100.0)
    assert EpisodeSummary.of(traj, params, 0.01) == EpisodeSummary(
        rmse_deg=pytest.approx(m["rmse_deg"]), peak_T_C=110.0, energy_J=pytest.approx(0.125),
        over_temperature=True, steps=100, episode_return=pytest.approx(50.0),
    )  # fmt: skip
    cool = Trajectory(traj.time, traj.reference, traj.voltage, traj.state * [1, 1, 0.5, 1, 1], traj.reward)
    assert not EpisodeSummary.of(cool, params, 0.01).over_temperature  # 55 °C at most
    assert "observer_rmse_T_C" not in episode_metrics(cool, (), 8.0, 100.0, 200e6, 0.01)


def test_step_response_on_a_known_signal():
    t = np.arange(0, 10, 0.01)
    initial = 0.0
    theta = np.radians(np.where(t < 2.0, t / 2.0 * 10.0, 10.0))  # ramp to 10° at 2 s, held
    theta = np.where(t < 2.0, theta, np.radians(10.0))
    overshoot, s05, s2, steady = step_response(t, theta, 0.0, 10.0, math.radians(10.0), initial)
    assert overshoot == pytest.approx(0.0, abs=1e-9)
    assert s05 == pytest.approx(1.9, abs=0.011)
    assert s2 == pytest.approx(1.96, abs=0.011)
    assert steady == pytest.approx(0.0, abs=1e-9)
    bump = np.radians(10.0 + np.where((t > 3) & (t < 4), 1.0, 0.0))
    overshoot, s05, *_ = step_response(t, bump, 0.0, 10.0, math.radians(10.0), initial)
    assert overshoot == pytest.approx(1.0)
    assert s05 == pytest.approx(4.0, abs=0.011)


def test_step_response_of_a_late_drift_on_exact_sample_times():
    """Samples every 0.25 s (exact in binary) over [0, 10) s of a step from −20° to 0°: the
    settling times are the first sample after the last one outside the band, the steady error the
    mean |e| over the samples of the last 2 s (t ≥ 9.75 − 2 = 7.75 s: nine of them)."""
    t = np.arange(40) * 0.25
    error_deg = np.full(40, 0.1)
    error_deg[:8] = -10.0  # t = 0 … 1.75 s: outside both bands
    error_deg[8:12] = -0.45  # t = 2 … 2.75 s: inside 0.5°, outside 2 % of 20° = 0.4°
    error_deg[37:] = 0.3  # t = 9.25 … 9.75 s: a late drift, inside both bands
    overshoot, s05, s2, steady = step_response(t, np.radians(error_deg), 0.0, 10.0, 0.0, math.radians(-20))
    assert overshoot == pytest.approx(0.3, rel=1e-12)
    assert s05 == 2.0  # the last sample outside 0.5° is at 1.75 s
    assert s2 == 3.0  # the last sample outside 0.4° is at 2.75 s
    assert steady == pytest.approx((6 * 0.1 + 3 * 0.3) / 9, rel=1e-12)  # 0.1667; the last 0.5 s: 0.3


def test_staircase_holds_upward_steps_10_s_and_downward_ones_30_s():
    """Levels at 25, 60, 40, 85 and 50 % of the stroke: up, up, down, up, down."""
    s = make_scenario("staircase")
    assert [t for t, _ in s.steps] == [0.0, 10.0, 20.0, 50.0, 60.0] and s.seconds == 90.0
    assert [t for t, _ in make_scenario("staircase", scale=0.5).steps] == [0.0, 5.0, 10.0, 25.0, 30.0]


def test_mismatch_scenario_sets_the_plant_20_percent_off():
    """Each changed plant field is 0.8× or 1.2× the nominal one, the signs drawn from the seed;
    the reference is the staircase's; the other scenarios leave the plant nominal."""
    from sma_gym.params import SMAArmParams

    nominal = SMAArmParams()
    signs = set()
    for seed in range(4):
        s = make_scenario("mismatch", seed=seed)
        assert {"h0", "k_s", "m_load"} <= set(s.plant), s.plant
        ratios = {f: v / getattr(nominal, f) for f, v in s.plant.items()}
        for f, r in ratios.items():
            assert r == pytest.approx(0.8) or r == pytest.approx(1.2), (f, r)
        signs.add(tuple(r > 1 for r in ratios.values()))
        assert np.array_equal(s.reference.levels, make_scenario("staircase").reference.levels)
    assert len(signs) > 1
    assert all(not make_scenario(n).plant for n in scenario_names() if n != "mismatch")


def test_scenarios_are_seeded_and_reachable():
    from sma_gym.env import REFERENCE_MARGIN_RAD
    from sma_gym.params import SMAArmParams
    from sma_gym.statics import reachable_range

    low, high = reachable_range(SMAArmParams(), REFERENCE_MARGIN_RAD)
    for name in scenario_names():
        a, b = make_scenario(name, seed=3), make_scenario(name, seed=3)
        assert np.array_equal(a.reference.levels, b.reference.levels) and a.plant == b.plant
        assert low - 1e-9 <= a.reference.levels.min() and a.reference.levels.max() <= high + 1e-9
    assert set(make_scenario("mismatch").plant) and make_scenario("noisy").noise_std == pytest.approx(5e-3)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("nope")


def test_benchmark_end_to_end_parallel_equals_serial(tmp_path):
    jobs = [Job(c, s, 0, 0.2) for s in ("step-up", "staircase") for c in ("lqr", "pid")]
    parallel = run_benchmark(jobs, workers=2, progress=lambda line: None)
    serial = run_benchmark(jobs[:2], workers=1, progress=lambda line: None)
    for (j1, m1, t1), (j2, m2, t2) in zip(parallel[:2], serial, strict=True):
        assert j1 == j2
        assert np.array_equal(t1["theta"], t2["theta"]) and np.array_equal(t1["voltage"], t2["voltage"])
        assert {k: v for k, v in m1.items() if k != "wall_s"} == {
            k: v for k, v in m2.items() if k != "wall_s"
        }
    for _, m, traj in parallel:
        assert np.isfinite(traj["theta"]).all() and m["time_over_T_max_s"] == 0.0
        assert m["rmse_deg"] > 0 and "observer_rmse_theta_deg" in m
    md = write_outputs(parallel, tmp_path, plots=True)
    assert "| step-up | lqr |" in md and "| staircase | pid |" in md
    assert "Infinity" not in (tmp_path / "results.json").read_text()
    for name in ("results.md", "results.csv", "results.json", "step-up.png", "staircase.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.glob(".*"))  # no temporary files left


@pytest.mark.parametrize("name", CLASSIC)
def test_a_reused_controller_acts_as_a_newly_designed_one(name):
    """The benchmark designs each classic law once per process and reuses it: its reset must
    clear all it learnt, so a run after another scenario equals the first run bit for bit."""
    first, other = Job(name, "mismatch", 0, 0.15), Job(name, "staircase", 1, 0.1)
    designed_controller.cache_clear()
    (_, m1, t1), _, (_, m2, t2) = (_run_job(job) for job in (first, other, first))
    assert np.array_equal(t1["voltage"], t2["voltage"]) and np.array_equal(t1["theta"], t2["theta"])
    assert m1["rmse_deg"] == m2["rmse_deg"]


def test_cli_has_benchmark():
    from training.cli import build_parser

    args = build_parser().parse_args(["benchmark", "--scenario", "step-up", "--controller", "pid"])
    assert args.scenario == "step-up" and args.jobs == 2


def test_run_without_policies_prints_a_note(tmp_path, monkeypatch, capsys):
    from training import benchmark
    from training.cli import UsageError, build_parser

    monkeypatch.setattr(benchmark, "POLICY_DIR", tmp_path / "no-policies")
    argv = ["benchmark", "--scenario", "step-up", "--controller", "pid", "--scale", "0.2", "--jobs", "1"]
    args = build_parser().parse_args([*argv, "--out", str(tmp_path / "out"), "--no-plots"])
    assert benchmark.run(args) == 0
    out = capsys.readouterr().out
    assert "no saved RL policies" in out and "| step-up | pid |" in out
    assert (tmp_path / "out" / "results.md").read_text().startswith("Command: `sma-gym benchmark --scenario")
    with pytest.raises(UsageError, match="unknown controller 'rl-none'; expected some of lqr,"):
        benchmark.run(build_parser().parse_args([*argv[:3], "--controller", "rl-none"]))


def test_policies_flag_benchmarks_the_policies_of_another_folder(tmp_path, capsys):
    """--policies DIR: DIR/<name>/ is rl-<name>, in the table and in the robustness study (whose
    worker processes find it too); a missing folder is refused by name."""
    import shutil

    pytest.importorskip("stable_baselines3")
    from training import benchmark, benchmark_command
    from training.cli import UsageError, build_parser

    shutil.copytree(benchmark.POLICY_DIR / "td3_integral_ekfui", tmp_path / "mine" / "candidate")
    argv = ["benchmark", "--scenario", "step-up", "--scale", "0.1", "--no-plots", "--policies"]
    mine = [*argv, str(tmp_path / "mine"), "--controller"]
    args = build_parser().parse_args([*mine, "rl-candidate,pid", "--jobs", "1", "--out", str(tmp_path / "o")])
    assert benchmark.run(args) == 0
    assert "| step-up | rl-candidate |" in capsys.readouterr().out
    assert f"--policies {tmp_path / 'mine'}" in (tmp_path / "o" / "results.md").read_text()
    study = [*mine, "rl-candidate", "--robustness", "2", "--jobs", "2", "--out", str(tmp_path / "r")]
    assert benchmark_command.run(build_parser().parse_args(study)) == 0
    assert "| rl-candidate |" in (tmp_path / "r" / "robustness.md").read_text()
    with pytest.raises(UsageError, match=r"--policies .*nowhere: no such folder"):
        benchmark.run(build_parser().parse_args([*argv, str(tmp_path / "nowhere")]))


@pytest.mark.slow
def test_full_suite_every_classic_controller_bounded_and_below_T_max():
    """The benchmark's safety figure on the whole default suite (≈ 30 s on 2 cores)."""
    from training.benchmark import CLASSIC

    jobs = [Job(c, s) for s in scenario_names() for c in CLASSIC]
    for job, m, traj in run_benchmark(jobs, workers=2, progress=lambda line: None):
        assert m["time_over_T_max_s"] == 0.0 and m["peak_T_C"] < 100.0, job
        assert m["max_abs_error_deg"] < 45.0 and np.isfinite(traj["voltage"]).all(), job
        assert "unbounded" not in m["status"] and "over T_max" not in m["status"], job
    by = {(j.controller, j.scenario): m for j, m, _ in run_benchmark([Job("lqr", "step-up")], workers=1)}
    m = by[("lqr", "step-up")]
    assert m["settle_05_s"] <= 4.0 and m["overshoot_deg"] <= 1.5 and m["steady_error_deg"] <= 0.2


def test_rl_policies_skipped_with_a_note_without_sb3(tmp_path, monkeypatch, capsys):
    from training import benchmark
    from training.cli import build_parser

    folder = tmp_path / "policies" / "fake"
    folder.mkdir(parents=True)
    (folder / "policy.json").write_text("{}")
    monkeypatch.setattr(benchmark, "POLICY_DIR", tmp_path / "policies")
    monkeypatch.setattr(benchmark, "rl_available", lambda: "stable-baselines3/torch not importable (test)")
    argv = ["benchmark", "--scenario", "step-up", "--scale", "0.1", "--jobs", "1", "--no-plots"]
    assert benchmark.run(build_parser().parse_args([*argv, "--out", str(tmp_path / "out")])) == 0
    out = capsys.readouterr().out
    assert "skipping 1 RL policies" in out and "rl-fake" not in out
    assert "| step-up | lqr |" in out and "| step-up | pid |" in out


def test_classic_controllers_get_the_default_observer_and_policies_the_one_they_record():
    """The classic controllers' EKF-UI has the package's default tuning; a saved policy's observer
    has the tuning its policy.json records (the first shipped ones were trained with P0_T = 1 °C²,
    not today's default)."""
    from types import SimpleNamespace

    from controllers.policy import PolicySpec
    from observers import EKFUI
    from training.benchmark import make_env, policy_env, policy_folders

    scenario = make_scenario("step-up", scale=0.1)
    assert make_env(scenario).get_wrapper_attr("observer").tuning == EKFUI().tuning
    folders = policy_folders()
    assert folders, "no shipped policies under training/policies"
    for folder in folders.values():
        spec = PolicySpec.read(folder)
        env = policy_env(SimpleNamespace(spec=spec, env_id=spec.env_id), scenario)
        p0 = env.get_wrapper_attr("observer").tuning.P0
        assert p0 == tuple(spec.env_kwargs["P0"]), folder
        assert p0[2] == 1.0 or folder.name not in ("ppo_ekfui", "td3_ekfui"), folder


@pytest.fixture
def changed_observer_defaults(monkeypatch):
    """EKF-UI with every tuning default changed, as a later package version might change them."""
    from dataclasses import dataclass

    from observers.estimators import EKFUI, SlidingModeTuning

    @dataclass(frozen=True)
    class Changed(SlidingModeTuning):
        Q: tuple = (2e-10, 2e-3, 2e-10, 2e10)
        R: float = 2e-6
        P0: tuple = (2e-4, 2e-4, 2e-4, 2e14)
        n_substeps: int | None = 20
        gate: float = 50.0
        max_rejections: int = 7
        rho: float = 1.0
        epsilon: float = 0.07

    monkeypatch.setattr(EKFUI, "TUNING", Changed)
    return Changed()


def test_saved_policies_keep_the_observer_they_record_whatever_the_defaults(changed_observer_defaults):
    """policy.json records the observer and its whole tuning; the benchmark's env, evaluate's and
    PolicyController.make_env build that observer, not the package's present defaults."""
    from dataclasses import asdict, fields
    from types import SimpleNamespace

    from controllers.policy import PolicyController, PolicySpec
    from observers.estimators import SlidingModeTuning
    from training.benchmark import make_env, policy_env, policy_folders

    scenario = make_scenario("step-up", scale=0.1)
    assert make_env(scenario).get_wrapper_attr("observer").tuning == changed_observer_defaults
    for folder in policy_folders().values():
        spec = PolicySpec.read(folder)
        assert spec.env_kwargs["observer"] == "ekf_ui", folder
        recorded = {f.name: spec.env_kwargs[f.name] for f in fields(SlidingModeTuning)}
        controller = PolicyController(
            SimpleNamespace(), wrappers=spec.wrappers, voltage_range=spec.voltage_range, spec=spec
        )
        for env in (policy_env(controller, scenario), controller.make_env(task="hold")):
            tuning = asdict(env.get_wrapper_attr("observer").tuning)
            assert {k: list(v) if isinstance(v, tuple) else v for k, v in tuning.items()} == recorded, folder
            env.close()


def test_episode_cost_is_the_sum_of_the_envs_cost():
    """A bare full-power episode passes T_max and σ_max: the benchmark's ``episode_cost`` is the
    sum of the env's ``info["cost"]`` over the same episode."""
    from training import benchmark
    from training.metrics import episode_metrics
    from training.runner import run_episode
    from training.scenarios import make_scenario

    class FullPower:
        def reset(self, seed=None):
            pass

        def act(self, observation, info):
            return np.array([5.0], dtype=np.float32)

    scenario = make_scenario("step-up", scale=0.3)
    env = benchmark.make_env(scenario)
    _, info = env.reset(seed=0, options={"reference": scenario.reference})
    total, done = 0.0, False
    while not done:
        _, _, terminated, truncated, info = env.step(FullPower().act(None, info))
        total += info["cost"]
        done = terminated or truncated
    traj = run_episode(benchmark.make_env(scenario), FullPower(), 0, {"reference": scenario.reference})
    p = env.unwrapped.episode_params
    metrics = episode_metrics(traj, (), p.resistance, p.T_max, p.sigma_max, env.unwrapped.dt)
    assert metrics["episode_cost"] == total > len(traj) * 0.5
