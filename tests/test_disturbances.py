"""The env's ``disturbances``: each one's effect against an independent fact, determinism, info,
validation, and the vector envs equal to N scalar envs with them."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

import sma_gym  # noqa: F401  (registers the ids)
from sma_gym import SMAArmParams
from sma_gym.disturbances import DISTURBANCE, check_disturbances
from sma_gym.env import SMAArmEnv
from sma_gym.model_terms import SLOT

P = SMAArmParams()
QUIET = {"task": "hold", "measurement_noise_std": 0.0}
EVERY_KIND = [
    {"kind": "torque_step", "torque": -0.03, "start": 0.3, "end": 2.5},
    {"kind": "torque_impulse", "impulse": 2e-4, "time": 0.5},
    {"kind": "torque_noise", "std": 0.004, "start": 0.1},
    {"kind": "supply_sag", "factor": 0.7, "start": 0.6, "end": 1.2},
    {"kind": "sensor_drift", "rate": 2e-3, "start": 0.2, "end": 1.8},
    {"kind": "ambient_step", "rise": 12.0, "start": 0.4, "end": 2.0},
    {"kind": "ambient_drift", "rate": 3.0, "start": 0.1},
]


def _run(env, volts, steps, seed=0):
    obs, info = env.reset(seed=seed)
    rows = [(obs, info)]
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.array([volts], dtype=np.float32))
        rows.append((obs, info))
    return rows


def _cold_equilibrium(torque: float) -> float:
    """θ (rad) where the elastic wire (ξ = 1, T = T_amb: no transformation) holds gravity, the
    spring and ``torque``: A r [σ_c − E (r/l0)(θ − θ_c)] = m g r_l cos θ + k_s (θ − θ_s0) − torque."""
    area_r, wire = P.cross_section * P.r, P.E * P.r / P.l0

    def balance(th):
        held = P.m_load * P.g * P.r_load * math.cos(th) + P.k_s * (th - P.theta_s0) - torque
        return area_r * (P.sigma_cold - wire * (th - P.theta_cold)) - held

    th = P.theta_cold
    for _ in range(50):  # Newton on the torque balance, derivative by hand
        slope = -area_r * wire + P.m_load * P.g * P.r_load * math.sin(th) - P.k_s
        th -= balance(th) / slope
    return th


def test_torque_step_moves_the_cold_arm_to_its_static_balance():
    """A load of −0.03 N m on the cold arm (no transformation) lowers it to the torque balance
    solved by hand, about 0.9° (the wire's elastic stiffness E A r²/l0 ≈ 1.8 N m/rad)."""
    env = SMAArmEnv(**QUIET, disturbances=[{"kind": "torque_step", "torque": -0.03, "start": 0.0}])
    rows = _run(env, 0.0, 300)
    theta = rows[-1][1]["state"][0]
    expected = _cold_equilibrium(-0.03)
    assert expected < P.theta_cold - math.radians(0.8)
    assert theta == pytest.approx(expected, abs=1e-9)
    assert rows[-1][1]["disturbance"][DISTURBANCE.external_torque] == -0.03
    undisturbed = _run(SMAArmEnv(**QUIET), 0.0, 300)[-1][1]["state"][0]
    assert undisturbed == pytest.approx(P.theta_cold, abs=1e-9)


def test_torque_impulse_gives_its_angular_momentum():
    """An impulse I on the arm at rest: ω right after ≈ I / J (the restoring torques act over the
    1 ms period only, ω_n dt ≈ 0.06), and only over that one period."""
    impulse = 2e-5
    knock = [{"kind": "torque_impulse", "impulse": impulse, "time": 0.0}]
    env = SMAArmEnv(**QUIET, dt=1e-3, sim_dt=1e-4, disturbances=knock)
    rows = _run(env, 0.0, 2)
    omega = rows[1][1]["state"][1]
    assert omega == pytest.approx(impulse / P.J, rel=0.03)
    assert rows[1][1]["disturbance"][DISTURBANCE.external_torque] == pytest.approx(impulse / 1e-3)
    assert rows[2][1]["disturbance"][DISTURBANCE.external_torque] == 0.0


def test_supply_sag_is_a_lower_voltage_at_the_wire():
    """A sag to s of the supply is the commanded V·s without sag, bit for bit (the Joule heating
    (s V)²/R); s = 0 keeps the wire at ambient; info["voltage"] stays the commanded V."""
    s = 0.6
    sag = SMAArmEnv(**QUIET, disturbances=[{"kind": "supply_sag", "factor": s, "start": 0.0}])
    plain = SMAArmEnv(**QUIET)
    sag.reset(seed=0)
    plain.reset(seed=0)
    for volts in np.linspace(4.5, 0.5, 150):
        *_, info = sag.step(np.array([volts], dtype=np.float32))
        *_, plain_info = plain.step(np.array([float(np.float32(volts)) * s]))
        np.testing.assert_array_equal(info["state"], plain_info["state"])
    assert info["voltage"] == float(np.float32(0.5)) and info["disturbance"][DISTURBANCE.supply_factor] == s
    off = SMAArmEnv(**QUIET, disturbances=[{"kind": "supply_sag", "factor": 0.0, "start": 0.0}])
    assert _run(off, 5.0, 50)[-1][1]["state"][2] == P.T_amb


def test_sensor_drift_biases_the_measurement_only():
    """Without noise the measured angle is θ + rate (t − start), held after ``end``; the plant
    does not move."""
    rate, start, end = 2e-3, 0.2, 0.5
    drift = [{"kind": "sensor_drift", "rate": rate, "start": start, "end": end}]
    env = SMAArmEnv(**QUIET, disturbances=drift)
    rows = _run(env, 0.0, 80)
    for k, (obs, info) in enumerate(rows):
        bias = rate * (min(max(k, 20), 50) - 20) * 0.01
        assert info["disturbance"][DISTURBANCE.sensor_bias] == pytest.approx(bias, abs=1e-15)
        assert obs[0] == pytest.approx(np.float32(info["state"][0] + bias), abs=1e-7)
        assert info["state"][0] == pytest.approx(P.theta_cold, abs=1e-9)
    assert rows[-1][0][0] == pytest.approx(P.theta_cold + rate * (end - start), abs=1e-6)


def test_ambient_step_warms_the_idle_wire_at_the_convective_rate_and_to_the_new_room():
    """At 0 V the cold wire sits at T_amb; a room ``rise`` warmer heats it at first at
    h(T_amb) A_s rise / (m_w c_p) (°C/s), and it settles at T_amb + rise; after ``end`` it
    cools back to T_amb. The arm does not move while T stays below the austenite start."""
    rise, start, end = 10.0, 0.5, 300.0  # the wire's thermal time constant here is ≈ 33 s
    env = SMAArmEnv(**QUIET, episode_seconds=600.0, disturbances=[
        {"kind": "ambient_step", "rise": rise, "start": start, "end": end}])  # fmt: skip
    rows = _run(env, 0.0, 60000)
    first_rate = (P.h0 + P.h2 * P.T_amb**2) * P.surface_area * rise / P.heat_capacity
    assert rows[50][1]["state"][2] == P.T_amb  # nothing before the start
    assert rows[51][1]["state"][2] - P.T_amb == pytest.approx(first_rate * 0.01, rel=0.02)
    assert rows[29999][1]["state"][2] == pytest.approx(P.T_amb + rise, abs=0.01)
    assert rows[-1][1]["state"][2] == pytest.approx(P.T_amb, abs=0.01)
    columns = [info["disturbance"][DISTURBANCE.ambient_rise] for _, info in rows]
    assert columns[1:51] == [0.0] * 50 and columns[51:30001] == [rise] * 29950 and columns[30001] == 0.0
    assert rows[29999][1]["state"][0] == pytest.approx(P.theta_cold, abs=math.radians(0.3))


def test_ambient_drift_ramps_the_room_and_holds_it_after_its_end():
    rate, start, end = 0.05, 1.0, 201.0
    env = SMAArmEnv(**QUIET, episode_seconds=600.0, disturbances=[
        {"kind": "ambient_drift", "rate": rate, "start": start, "end": end}])  # fmt: skip
    rows = _run(env, 0.0, 60000)
    for k in (100, 600, 20100, 40000):
        expected = rate * (min(max(k - 1, 100), 20100) - 100) * 0.01  # the period from step k - 1
        assert rows[k][1]["disturbance"][DISTURBANCE.ambient_rise] == pytest.approx(expected, abs=1e-12)
    # the wire lags the ramp by about its thermal time constant (≈ 33 s, 1.6 °C), then settles
    lag = P.T_amb + rate * (end - start) - rows[20100][1]["state"][2]
    assert 1.0 < lag < 2.0
    assert rows[-1][1]["state"][2] == pytest.approx(P.T_amb + rate * (end - start), abs=0.01)


def test_white_noise_torque_is_seeded_on_its_own_stream():
    """Same seed, same torques; another seed, others; the draws are N(0, std²); the measurement
    noise and the reference stay those of the undisturbed env (its own child stream)."""
    std = 0.004
    kw = {"task": "steps", "disturbances": [{"kind": "torque_noise", "std": std}]}

    def torques(seed):
        rows = _run(SMAArmEnv(**kw), 1.0, 600, seed)
        return np.array([info["disturbance"][DISTURBANCE.external_torque] for _, info in rows[1:]]), rows

    a, rows = torques(3)
    b, _ = torques(3)
    c, _ = torques(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a) == pytest.approx(std, rel=0.1) and abs(np.mean(a)) < 4 * std / math.sqrt(a.size)
    plain = _run(SMAArmEnv(task="steps"), 1.0, 600, 3)
    noise = [obs[0] - info["state"][0] for obs, info in rows]
    plain_noise = [obs[0] - info["state"][0] for obs, info in plain]
    np.testing.assert_allclose(noise, plain_noise, atol=1e-6)
    assert [info["reference"] for _, info in rows] == [info["reference"] for _, info in plain]


def test_zero_disturbances_change_nothing_and_the_key_is_only_there_with_some():
    """A zero torque step, a factor-1 sag and a zero drift give the undisturbed trajectory bit for
    bit (the slots add 0 and multiply by 1); without disturbances info has no "disturbance"."""
    zero = [
        {"kind": "torque_step", "torque": 0.0, "start": 0.0},
        {"kind": "supply_sag", "factor": 1.0, "start": 0.0},
        {"kind": "sensor_drift", "rate": 0.0, "start": 0.0},
        {"kind": "ambient_step", "rise": 0.0, "start": 0.0},
        {"kind": "ambient_drift", "rate": 0.0, "start": 0.0},
    ]
    a = _run(SMAArmEnv(task="steps", disturbances=zero), 3.0, 400, 1)
    b = _run(SMAArmEnv(task="steps", disturbances=[]), 3.0, 400, 1)
    for (obs, info), (obs_b, info_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs, obs_b)
        np.testing.assert_array_equal(info["state"], info_b["state"])
    assert "disturbance" in a[0][1] and "disturbance" not in b[0][1]


def test_the_observer_keeps_the_nominal_model():
    env = gym.make("sma_gym:SMAArmEstimated-v0", **QUIET, disturbances=EVERY_KIND)
    env.reset(seed=0)
    for _ in range(100):
        *_, info = env.step(np.array([2.0], dtype=np.float32))
    model = env.unwrapped._core, env.get_wrapper_attr("observer").kernel.constants[2]
    assert model[0][SLOT.EXTERNAL_TORQUE] != 0.0 and model[0][SLOT.SUPPLY_FACTOR] == 0.7
    assert model[0][SLOT.T_AMB] == pytest.approx(P.T_amb + 12.0 + 3.0 * 0.89, abs=1e-12)  # from step 99
    observer_slots = model[1][[SLOT.EXTERNAL_TORQUE, SLOT.SUPPLY_FACTOR, SLOT.SENSOR_BIAS, SLOT.T_AMB]]
    assert observer_slots.tolist() == [0.0, 1.0, 0.0, P.T_amb]
    assert info["disturbance"].shape == (4,)


@pytest.mark.parametrize("env_id", ["sma_gym:SMAArm-v0", "sma_gym:SMAArmEstimated-v0"])
def test_vector_env_equals_scalar_envs_with_disturbances(env_id):
    """Every kind at once, across autoresets: the native vector env equals a SyncVectorEnv of
    scalar envs bit for bit, info["disturbance"] included."""
    kw = {"task": "steps", "disturbances": EVERY_KIND, "max_episode_steps": 150}
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    sync = SyncVectorEnv([lambda: gym.make(env_id, **kw) for _ in range(3)])
    obs, info = vec.reset(seed=7)
    obs_s, info_s = sync.reset(seed=7)
    volts = np.random.default_rng(0).uniform(0.0, 5.0, (320, 3, 1)).astype(np.float32)
    for k, a in enumerate(volts):
        np.testing.assert_array_equal(obs, obs_s, err_msg=str(k))
        for key in ("state", "disturbance"):
            np.testing.assert_array_equal(info[key], info_s[key], err_msg=f"{key} {k}")
        obs, reward, _, truncated, info = vec.step(a)
        obs_s, reward_s, _, truncated_s, info_s = sync.step(a)
        np.testing.assert_array_equal(reward, reward_s)
        np.testing.assert_array_equal(truncated, truncated_s)
    assert truncated.dtype == bool and np.ptp(info["disturbance"][:, DISTURBANCE.external_torque]) > 0


@pytest.mark.parametrize(
    ("value", "error", "match"),
    [
        ({"kind": "torque_step", "torque": 1.0, "start": 0.0}, TypeError, "list of dicts"),
        (["torque_step"], TypeError, r"disturbances\[0\] must be a dict"),
        ([{"kind": "earthquake"}], ValueError, r"\['kind'\] must be one of"),
        ([{"kind": "torque_step", "torque": 1.0}], ValueError, r"missing \['start'\]"),
        ([{"kind": "torque_step", "torque": 1.0, "start": 0, "dt": 1}], ValueError, r"unknown \['dt'\]"),
        ([{"kind": "torque_step", "torque": math.nan, "start": 0.0}], ValueError, "'torque'.*finite"),
        ([{"kind": "torque_step", "torque": "1", "start": 0.0}], ValueError, "'torque'.*real number"),
        ([{"kind": "torque_step", "torque": 1.0, "start": -1.0}], ValueError, "'start'.*>= 0"),
        ([{"kind": "torque_step", "torque": 1.0, "start": 1.0, "end": 1.0}], ValueError, "one control"),
        ([{"kind": "supply_sag", "factor": 1.5, "start": 0.0}], ValueError, r"in \[0, 1\]"),
        ([{"kind": "torque_noise", "std": -1.0}], ValueError, ">= 0"),
        ([{"kind": "torque_impulse", "impulse": 1.0, "time": math.inf}], ValueError, "finite time"),
        ([{"kind": "ambient_drift", "rate": -0.1, "start": 1.0}], ValueError, "absolute zero"),
        ([{"kind": "ambient_step", "rise": -300.0, "start": 1.0}], ValueError, "absolute zero"),
        ([{"kind": "ambient_step", "rise": math.inf, "start": 1.0}], ValueError, "'rise'.*finite"),
    ],
)
def test_bad_disturbances_are_refused_with_what_was_expected(value, error, match):
    with pytest.raises(error, match=match):
        SMAArmEnv(disturbances=value)
    with pytest.raises(error, match=match):
        gym.make_vec(
            "sma_gym:SMAArm-v0", num_envs=2, vectorization_mode="vector_entry_point", disturbances=value
        )


def test_ambient_scenario_changes_the_room_and_pid_holds_through_it():
    from training import benchmark
    from training.scenarios import SHADE_DROP_C, SUN_RISE_C, make_scenario

    scenario = make_scenario("ambient")
    env = benchmark.make_env(scenario)
    metrics, traj = benchmark.run_scenario(benchmark.designed_controller("pid", guard=True), scenario, env)
    rises = []
    env.reset(seed=0, options={"reference": scenario.reference})
    for v in traj.voltage[:5000]:
        *_, info = env.step(np.array([v], np.float32))
        rises.append(info["disturbance"][DISTURBANCE.ambient_rise])
    assert max(rises) == pytest.approx(SUN_RISE_C) and min(rises) == -SHADE_DROP_C
    assert metrics["status"] == "ok" and metrics["steady_error_deg"] < 0.5 and metrics["peak_T_C"] < 100.0


def test_times_are_rounded_to_the_control_grid():
    d = check_disturbances([{"kind": "torque_step", "torque": 1.0, "start": 0.304, "end": 0.996}], 0.01)
    assert (d.items[0].start_step, d.items[0].end_step) == (30, 100)
    assert check_disturbances([], 0.01) is None and check_disturbances(None, 0.01) is None


# The benchmark's `disturbance` scenario ----------------------------------------------------------
def test_disturbance_scenario_holds_one_level_through_a_load_and_its_release():
    from training.scenarios import LOAD_TORQUE_NM, load_side, make_scenario

    s = make_scenario("disturbance")
    assert [e.time for e in s.events] == [t for t, _ in s.steps[1:]] == [15.0, 30.0]
    assert len(set(s.reference.levels)) == 1 and s.seconds == 60.0
    assert [e.side for e in s.events] == ["heating", "cooling"]
    assert (load_side(-0.01), load_side(0.01)) == ("heating", "cooling")
    (load,) = s.disturbances
    assert (load["torque"], load["start"], load["end"]) == (LOAD_TORQUE_NM, 15.0, 30.0) and LOAD_TORQUE_NM < 0
    short = make_scenario("disturbance", scale=0.5)
    assert [e.time for e in short.events] == [7.5, 15.0] and short.disturbances[0]["end"] == 15.0


def test_recovery_reads_the_settling_time_of_each_event_step():
    from training.scenarios import make_scenario, recovery, recovery_notes

    s = make_scenario("disturbance")
    per_step = [{"settle_05_s": v} for v in (2.0, 4.0, math.inf)]
    rows = recovery(s, {"per_step": per_step})
    assert [(r["side"], r["recovery_s"], r["target_s"], r["met"]) for r in rows] == [
        ("heating", 4.0, 5.0, True),
        ("cooling", math.inf, None, None),
    ]
    late = recovery(s, {"per_step": [{"settle_05_s": v} for v in (2.0, 6.0, 9.0)]})
    assert late[0]["met"] is False
    assert recovery_notes(late) == [
        "load -0.05 N m: back in 6.0 s (over 5 s)",
        "load released: back in 9.0 s (needs passive cooling)",
    ]
    assert "not back" in recovery_notes(rows)[1]
    unreachable = {**late[0], "met": False, "fastest_s": 7.0}
    assert recovery_notes([unreachable]) == [
        "load -0.05 N m: back in 6.0 s (over 5 s; out of reach: 7.0 s at V_max)"
    ]
    with pytest.raises(ValueError, match="2 step responses for 3 steps"):
        recovery(s, {"per_step": per_step[:2]})


def test_lqr_recovers_from_the_load_by_heating_but_not_fast_from_its_release():
    """On the benchmark's env the load pulls the held arm down (the plant sees it, the observer
    not); LQR heats back, but slowly: the load raises the wire's stress, and the wire pulls again only
    once heated past its return point (≈ 4 °C more), which LQR's gentle gain takes ≈ 15 s to do;
    after the release only passive cooling brings it back."""
    from training.benchmark import Job, _run_job

    _, m, traj = _run_job(Job("lqr", "disturbance"))
    load, release = m["recovery"]
    assert not load["met"] and 5.0 < load["recovery_s"] <= 20.0
    assert release["side"] == "cooling" and release["recovery_s"] > 5.0
    # the physical bound: V_max brings the arm back within a fraction of a second of the load,
    # V = 0 not within 5 s of the release; no controller does better than either
    assert 0.0 < load["fastest_s"] < 1.0 and load["fastest_s"] <= load["recovery_s"]
    assert 5.0 < release["fastest_s"] <= release["recovery_s"]
    t, error = traj["time"], np.degrees(traj["theta"] - traj["reference"])
    assert error[(t >= 15.0) & (t < 16.0)].min() < -0.5  # the arm sags under the load
    assert error[(t >= 30.0) & (t < 35.0)].max() > 2.0  # and rises when it is released
    assert (
        "over 5 s" in m["status"]
        and f"passive cooling, {release['fastest_s']:.1f} s at best" in m["status"]
    )
