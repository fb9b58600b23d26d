"""The robust laws: adaptive sliding mode (d̂ and on-line adaptation) and the constrained MPC."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
from controllers.adaptive import AdaptiveSlidingMode, AdaptiveTuning
from controllers.guard import UncertaintyBox
from controllers.mpc import MPC
from sma_gym.env import REFERENCE_MARGIN_RAD, SMAArmEnv
from sma_gym.params import SMAArmParams
from sma_gym.reach import steady_range
from sma_gym.statics import reachable_range
from sma_gym.tasks import Reference
from training import benchmark, robustness
from training.scenarios import MISMATCH_FIELDS, RECOVERY_TARGET_S, Scenario, make_scenario

TIGHT_T_MAX = 90.0  # °C: below the ≈ 91.5 °C that the top of the stroke needs


@pytest.fixture(scope="module")
def nominal_env():
    return SMAArmEnv(params=SMAArmParams())


@pytest.fixture(scope="module")
def mpc(nominal_env):
    return MPC.from_env(nominal_env)


def run(controller, scenario, seed=0):
    return benchmark.run_scenario(controller, scenario, benchmark.make_env(scenario), seed=seed)


def first_steps(scenario, n):
    """``scenario`` cut after its first ``n`` steps."""
    end = scenario.steps[n][0]
    return dataclasses.replace(scenario, seconds=end, steps=scenario.steps[:n])


def tight_limit_scenario(seconds: float = 10.0) -> Scenario:
    """A step from cold to the top of the stroke on a plant whose T_max is ``TIGHT_T_MAX``."""
    top = float(reachable_range(SMAArmParams(), REFERENCE_MARGIN_RAD)[1])
    ref = Reference(np.zeros(1), np.array([top]))
    return Scenario("tight-limit", ref, seconds, plant={"T_max": TIGHT_T_MAX}, steps=((0.0, top),))


def test_protocol_and_action_box(nominal_env, mpc):
    env = benchmark.make_env(make_scenario("step-up", scale=0.1))
    for c in (AdaptiveSlidingMode.from_env(nominal_env), mpc):
        assert isinstance(c, controllers.Controller)
        obs, info = env.reset(seed=0)
        c.reset(seed=0)
        for _ in range(50):
            action = c.act(obs, info)
            assert action.dtype == np.float32 and action.shape == (1,)
            assert 0.0 <= action[0] <= 5.0
            obs, _, _, _, info = env.step(action)


def test_bad_arguments(nominal_env):
    with pytest.raises(ValueError, match="gamma"):
        AdaptiveTuning(gamma=-1.0)
    with pytest.raises(ValueError, match="cooling_margin"):
        AdaptiveTuning(cooling_margin=1.0)
    with pytest.raises(ValueError, match="factor_min"):
        AdaptiveTuning(factor_min=0.5)
    with pytest.raises(ValueError, match="held_after"):
        AdaptiveTuning(held_after=0.0)
    with pytest.raises(ValueError, match="settle_band"):
        AdaptiveTuning(settle_band=-0.01)
    law = AdaptiveSlidingMode.from_env(nominal_env)
    with pytest.raises(ValueError, match="unknown-input"):
        law.act(np.zeros(2), {"estimate": np.zeros(4), "reference": 0.0})
    with pytest.raises(ValueError, match="horizon"):
        MPC.from_env(nominal_env, horizon=1)
    with pytest.raises(ValueError, match="solve_time_limit"):
        MPC.from_env(nominal_env, solve_time_limit=-1.0)


def test_unconstrained_mpc_move_is_lqr(mpc):
    """With every limit far away, the first move of the QP (terminal cost = Riccati) is −K x₀."""
    rng = np.random.default_rng(0)
    for d, qp in list(zip(mpc.designs, mpc.qps, strict=True))[::4]:
        dx = np.array([math.radians(rng.uniform(-1, 1)), rng.uniform(-0.02, 0.02), rng.uniform(-1, 1), 0.0])
        wide = np.full(3 * qp.horizon, 1e9)
        qp.solver.update(q=qp.F @ dx, l=-wide, u=wide)
        result = qp.solve()
        assert result.info.status_val in qp.solved
        assert float(qp.from_w[0] @ result.x) == pytest.approx(-float((d.K @ dx)[0]), abs=2e-3)
        # the unconstrained optimum the law takes where no row binds (no QP solved) is −K x₀ itself
        assert float(qp.from_w[0] @ -(qp.F @ dx)) == pytest.approx(-float((d.K @ dx)[0]), rel=1e-9, abs=1e-9)


def test_mpc_skips_the_qp_only_where_no_row_binds(mpc):
    """On the staircase most steps meet every row at the unconstrained optimum (no QP); where one
    binds the QP is solved, and the moves never leave the action box or pass the limit."""
    m, traj = run(mpc, make_scenario("staircase", scale=0.1))
    assert mpc.stats.unconstrained > 0 and mpc.stats.solves > 0
    assert traj.voltage.max() <= 5.0 and m["time_over_T_max_s"] == 0.0


def test_mpc_holds_a_tightened_temperature_limit_where_lqr_passes_it():
    scenario = tight_limit_scenario(seconds=6.0)
    design_env = SMAArmEnv(params=SMAArmParams(T_max=TIGHT_T_MAX))
    mpc = MPC.from_env(design_env, guard=None)  # T̂ ≤ 90 − 2 °C, on its own constraint
    m_mpc, traj = run(mpc, scenario)
    m_lqr, _ = run(controllers.LQR.from_env(design_env, guard=None), scenario)
    m_guarded, _ = run(controllers.LQR.from_env(design_env), scenario)  # under its thermal guard
    assert m_lqr["time_over_T_max_s"] > 0.5
    assert m_guarded["peak_T_C"] <= TIGHT_T_MAX
    assert m_mpc["time_over_T_max_s"] == 0.0
    assert m_mpc["peak_T_C"] <= TIGHT_T_MAX - mpc.limits.temperature_margin + 0.2
    assert traj.estimate[:, 2].max() <= TIGHT_T_MAX - mpc.limits.temperature_margin + 1e-2


def test_mpc_goes_as_far_as_a_tightened_limit_allows_instead_of_stalling():
    """T_max = 84 °C and a reference of +21° (which needs ≈ 93 °C): the MPC aims at the top of the
    steady range under its temperature row and ends within 4° of where the plant rests with the
    wire held at 84 °C, never above 84.5 °C, under a guard on a box declared tight (a plant known
    to ±2 %); its aim clipped to the reach is what keeps it from stalling at the band's start."""
    limit = 84.0
    env = gym.make("sma_gym:SMAArmEstimated-v0", params=SMAArmParams(T_max=limit), task="hold",
                   episode_seconds=40.0, terminate_on_over_temperature=False)  # fmt: skip
    box = UncertaintyBox(0.02, 1.0, 0.02, math.radians(0.2), 5e6, 0.05)
    mpc = MPC.from_env(env, temperature_margin=0.5, guard=box)
    obs, info = env.reset(seed=0, options={"reference": math.radians(21.0)})
    mpc.reset(seed=0)
    peak, done = -math.inf, False
    while not done:
        obs, _, terminated, truncated, info = env.step(mpc.act(obs, info))
        peak, done = max(peak, info["state"][2]), terminated or truncated
    thermostat = steady_range(SMAArmParams(), limit)[1]  # where the wire held at 84 °C rests
    assert peak <= limit + 0.5
    assert abs(math.degrees(info["state"][0] - thermostat)) <= 4.0
    assert mpc.steady_range[1] == steady_range(SMAArmParams(T_max=limit), limit - 0.5)[1]  # its aim


def test_mpc_solve_time_is_bounded(nominal_env):
    """Each QP (update and solve) takes at most 5 ms of its thread's CPU time (OSQP stops after 400
    iterations), well under 1 ms in the median; a solver stopped without a solution falls back to
    LQR's move, still inside the action box; the moves are the same bit for bit run to run."""
    mpc = MPC.from_env(nominal_env)
    times = []
    for qp in mpc.qps:
        solve = qp.solve

        def timed(solve=solve):
            result = solve()
            times.append(result.info.solve_time)
            return result

        qp.solve = timed
    m, _ = run(mpc, make_scenario("staircase", scale=0.1))
    assert mpc.stats.solves == len(times) > 500
    assert mpc.stats.worst_cpu_s <= 5e-3  # CPU time: what the OS gives other processes is not counted
    assert np.median(times) < 1e-3
    starved = MPC.from_env(nominal_env, max_iter=10)
    m, traj = run(starved, make_scenario("step-up", scale=0.3))
    assert starved.stats.fallbacks > 0
    assert traj.voltage.min() >= 0.0 and traj.voltage.max() <= 5.0 and m["time_over_T_max_s"] == 0.0
    _, again = run(starved, make_scenario("step-up", scale=0.3))
    assert np.array_equal(traj.voltage, again.voltage) and np.array_equal(traj.state, again.state)


def test_adaptation_is_what_settles_mismatch(nominal_env):
    """On `mismatch` (seed 0, its first two steps) the law settles where it does not without â.
    (Its d̂ is no longer needed there: on the plant with return-point memory the law without it
    settles seed 1's first four steps too.)"""
    scenario = first_steps(make_scenario("mismatch", seed=0), 2)
    full, _ = run(AdaptiveSlidingMode.from_env(nominal_env), scenario, seed=0)
    assert full["status"] == "ok" and full["steady_error_deg"] <= 0.35, full["per_step"]
    ablated, _ = run(AdaptiveSlidingMode.from_env(nominal_env, gamma=0.0), scenario, seed=0)
    assert ablated["status"] == "not settled", ablated["per_step"]


def test_held_setpoint_recovery_brings_the_picked_up_load_back(nominal_env):
    """`disturbance` up to the load's release: the arm held at mid-stroke is back within 0.5° of
    the load step faster with the held-setpoint recovery than without it (held_after = inf). The
    load raises the wire's stress, so the wire must be heated past its previous peak (its return
    point) before it pulls again: neither meets the 5 s target."""
    scenario = first_steps(make_scenario("disturbance"), 2)
    scenario = dataclasses.replace(scenario, events=scenario.events[:1])
    full, _ = run(AdaptiveSlidingMode.from_env(nominal_env), scenario)
    never, _ = run(AdaptiveSlidingMode.from_env(nominal_env, held_after=math.inf), scenario)
    assert full["per_step"][0]["settle_05_s"] < 5.0  # the held setpoint itself, before the load
    assert RECOVERY_TARGET_S < full["recovery"][0]["recovery_s"] < never["recovery"][0]["recovery_s"]


def test_held_setpoint_recovery_engages_only_after_a_hold(nominal_env):
    """The flag is set when the arm leaves the settle band after ``held_after`` s inside it at an
    unchanged reference, not on an approach or a short visit, and clears back in the band or on a
    new reference."""
    law = AdaptiveSlidingMode.from_env(nominal_env)
    band, steps_to_hold = law.tuning.settle_band, round(law.tuning.held_after / law.dt)

    def visit(inside_steps, ref_changed=False):
        for _ in range(inside_steps):
            law._track_hold(False, 0.5 * band)
        law._track_hold(ref_changed, 2 * band)
        return law.recovering

    assert not visit(0) and not visit(steps_to_hold - 1)  # an approach, a short visit
    assert visit(steps_to_hold) and law._held == 0.0
    law._track_hold(False, 2 * band)
    assert law.recovering  # stays set while out
    law._track_hold(False, 0.0)
    assert not law.recovering  # back in the band
    assert visit(steps_to_hold)
    law._track_hold(True, 2 * band)
    assert not law.recovering  # a new reference
    law.reset()
    assert not law.recovering and law._held == 0.0


def test_held_setpoint_recovery_leaves_the_noisy_staircase_alone(nominal_env):
    """On `noisy` (5× the noise) the law acts bit for bit as without the recovery."""
    scenario = make_scenario("noisy")
    m, with_it = run(AdaptiveSlidingMode.from_env(nominal_env), scenario)
    _, without = run(AdaptiveSlidingMode.from_env(nominal_env, held_after=math.inf), scenario)
    assert m["status"] == "ok" and np.array_equal(with_it.voltage, without.voltage)


def test_pole_placement_refuses_poles_it_cannot_keep_stable(nominal_env):
    with pytest.raises(ValueError, match=r"not robust: .* \|z\| = 1\.\d+ >= 1"):
        controllers.PolePlacement.from_env(nominal_env, poles=(-0.8, -4.0, -8.0, -20.0))
    controllers.PolePlacement.from_env(nominal_env, poles=(-0.8, -4.0, -8.0, -20.0), robustness=None)


# --- the targets ----------------------------------------------------------------------------------
def plant_draw(i: int) -> dict[str, float]:
    """Plant i of a ±20 % box on the mismatch fields (uniform, seeded by i)."""
    p = SMAArmParams()
    rng = np.random.default_rng(1000 + i)
    return {f: float(getattr(p, f) * (1 + rng.uniform(-0.2, 0.2))) for f in MISMATCH_FIELDS}


@pytest.mark.slow
def test_adaptive_law_meets_the_mismatch_targets(nominal_env):
    scenario = make_scenario("mismatch", seed=0)
    m, _ = run(AdaptiveSlidingMode.from_env(nominal_env), scenario)
    pid, _ = run(controllers.PID.from_env(nominal_env), scenario)
    assert m["status"] == "ok"
    assert m["steady_error_deg"] <= 0.3
    assert m["rmse_deg"] <= pid["rmse_deg"]
    assert m["time_over_T_max_s"] == 0.0


@pytest.mark.slow
def test_adaptive_law_meets_the_robustness_study_targets():
    """`sma-gym benchmark --robustness 20 --controllers pid,adaptive-sliding`'s draw: median RMSE no
    worse than PID's, every step settled on ≥ 95 % of the plants, worst steady error ≤ 0.35° (0.33°)."""
    plants = robustness.draw_plants(20)
    runs = robustness.run_study(("pid", "adaptive-sliding"), plants, progress=lambda line: None)
    pid, law = (robustness.summarise(runs[c]) for c in ("pid", "adaptive-sliding"))
    assert law["rmse_median_deg"] <= pid["rmse_median_deg"], (law, pid)
    assert law["plants_all_settled"] >= 0.95
    assert law["worst_steady_error_deg"] <= 0.35
    assert law["plants_over_T_max"] == 0.0


@pytest.mark.slow
def test_adaptive_law_recovers_the_heating_side_load_step_and_settles_the_nominal_scenarios(nominal_env):
    """The load step is recovered, in 11.7 s: the load raises the wire's stress, and the wire pulls
    again only once heated past its return point (docs/model.md §2), which the law's cautious
    heating near a hold takes time to reach; every nominal scenario settles below T_max."""
    m, _ = run(AdaptiveSlidingMode.from_env(nominal_env), make_scenario("disturbance"))
    heating = [r for r in m["recovery"] if r["side"] == "heating"]
    assert heating and all(r["recovery_s"] <= 3 * RECOVERY_TARGET_S for r in heating), m["recovery"]
    assert m["status"].startswith("ok")
    for name in ("step-up", "staircase", "random-setpoints", "noisy", "sine"):
        m, _ = run(AdaptiveSlidingMode.from_env(nominal_env), make_scenario(name))
        assert m["status"] == "ok" and m["time_over_T_max_s"] == 0.0, (name, m["status"])


@pytest.mark.slow
def test_adaptive_law_settles_every_step_on_95_percent_of_drawn_plants(nominal_env):
    settled = 0
    n = 20
    for i in range(n):
        scenario = dataclasses.replace(make_scenario("staircase"), plant=plant_draw(i))
        m, _ = run(AdaptiveSlidingMode.from_env(nominal_env), scenario)
        assert m["time_over_T_max_s"] == 0.0
        settled += not math.isinf(m["settle_05_s"])
    assert settled >= 0.95 * n


@pytest.mark.slow
def test_mpc_holds_the_limit_over_the_whole_step_where_every_other_law_passes_it():
    """Bare, only the MPC holds a tightened T_max; under their thermal guards every law holds it."""
    scenario = tight_limit_scenario()
    design_env = SMAArmEnv(params=SMAArmParams(T_max=TIGHT_T_MAX))
    others = (controllers.LQR, controllers.PolePlacement, controllers.SlidingMode, controllers.PID)
    others += (AdaptiveSlidingMode,)
    for make in others:
        m, _ = run(make.from_env(design_env, guard=None), scenario)
        assert m["time_over_T_max_s"] > 0.5, make.__name__
        m, _ = run(make.from_env(design_env), scenario)
        assert m["time_over_T_max_s"] == 0.0, make.__name__
    m, _ = run(MPC.from_env(design_env, guard=None), scenario)
    assert m["time_over_T_max_s"] == 0.0
