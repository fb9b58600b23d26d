"""The steady range under a temperature limit and the reference governor (sma_gym.reach)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from sma_gym import physics
from sma_gym.params import SMAArmParams
from sma_gym.quasi_static import voltage_for
from sma_gym.reach import reach, steady_range
from sma_gym.statics import equilibrium_angle
from sma_gym.tasks import Reference
from sma_gym.vector_env import SMAArmVectorEnv

NOMINAL = SMAArmParams()
PLANTS = {
    "nominal": NOMINAL,
    "hot room": NOMINAL.replace(T_amb=35.0),
    "box corner": NOMINAL.replace(h0=NOMINAL.h0 * 0.7, c_p=NOMINAL.c_p * 0.7, r_e=NOMINAL.r_e * 0.7,
                                  m_load=NOMINAL.m_load * 1.3, A_f=80.0),
}  # fmt: skip


def held_angle(params: SMAArmParams, limit: float, seconds: float = 60.0) -> float:
    """θ (rad) after ``seconds`` of a thermostat that ends every 10 ms period at ``limit`` (°C)."""
    plant, x = params.plant_vector(), params.cold_state()
    memories = physics.initial_memories(x, plant)
    for _ in range(round(seconds / 0.01)):
        physics.advance(x, memories, voltage_for(x[2], (limit - x[2]) / 0.01, params), 10, 1e-3, plant)
    return float(x[0])


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("limit", [84.0, 90.0, 120.0])
def test_steady_top_is_where_the_plant_comes_to_rest_at_the_limit(name, limit):
    p = PLANTS[name]
    low, high = steady_range(p, limit)
    assert low == p.theta_cold
    assert abs(math.degrees(held_angle(p, limit) - high)) < 0.01


def test_steady_range_grows_with_the_limit_and_stops_at_the_hot_end():
    tops = [steady_range(NOMINAL, limit)[1] for limit in (75.0, 84.0, 90.0, 100.0, 150.0)]
    assert np.all(np.diff(tops) >= 0) and tops[1] < tops[2]
    # past A_f the wire is austenite: only thermal expansion moves it further, slowly
    assert (tops[4] - tops[3]) / 50.0 < 0.02 * (tops[2] - tops[1]) / 6.0
    # below the austenite start the wire stays martensite: only thermal expansion moves it
    assert steady_range(NOMINAL, 60.0)[1] == pytest.approx(equilibrium_angle(1.0, 60.0, NOMINAL), abs=1e-9)


def test_a_limit_v_max_cannot_hold_is_replaced_by_what_it_holds():
    weak = NOMINAL.replace(V_max=1.3)
    top = steady_range(weak, 500.0)[1]
    assert reach(weak, 500.0).temperature_limit < 500.0
    assert top == pytest.approx(held_angle(weak, 500.0, seconds=150.0), abs=1e-4)


def test_heating_is_bounded_by_the_supply_and_cooling_by_convection():
    base = reach(NOMINAL)
    assert base.rise_time < base.fall_time  # heating is fast, natural cooling slow
    assert base.rise_speed > base.fall_speed > 0
    stronger = reach(NOMINAL.replace(V_max=7.0))
    assert stronger.rise_time < base.rise_time
    assert stronger.fall_time == pytest.approx(base.fall_time, abs=0.011)  # the top is the same state
    breezy = reach(NOMINAL.replace(h0=NOMINAL.h0 * 1.5))
    assert breezy.fall_time < 0.8 * base.fall_time
    assert base.clip(1.0) == base.high and base.clip(-1.0) == base.low


@pytest.mark.parametrize("limit", [NOMINAL.T_amb, math.nan, math.inf, "90"])
def test_bad_limit_is_refused(limit):
    with pytest.raises(ValueError, match="temperature_limit"):
        steady_range(NOMINAL, limit)


def test_reference_clip_and_its_bounds():
    ref = Reference(np.array([0.0, 1.0]), np.array([-1.0, 1.0])).clipped(-0.3, 0.3)
    assert list(ref(np.array([0.5, 1.5]))) == [-0.3, 0.3]
    assert list(ref.requested(np.array([0.5, 1.5]))) == [-1.0, 1.0]
    for low, high in ((0.3, 0.3), (math.nan, 0.3), (0.3, -0.3), (math.inf, math.inf)):
        with pytest.raises(ValueError, match="bounds"):
            Reference.constant(0.0).clipped(low, high)


def run(env, voltages, **reset):
    obs, info = env.reset(seed=3, **reset)
    rows = [(obs, info)]
    for v in voltages:
        obs, _, _, _, info = env.step(np.array([v], np.float32))
        rows.append((obs, info))
    return rows


def test_governor_clips_an_unreachable_reference_and_flags_it():
    env = gym.make("sma_gym:SMAArm-v0", reference_governor=True)
    top = steady_range(NOMINAL)[1]
    rows = run(env, [2.0] * 20, options={"reference": 0.45})
    for obs, info in rows:
        assert obs[1] == np.float32(top) and info["reference"] == top
        assert info["reference_requested"] == 0.45 and info["reference_governed"]
    rows = run(env, [2.0] * 5, options={"reference": 0.1})
    assert all(info["reference"] == 0.1 and not info["reference_governed"] for _, info in rows)


def test_governor_leaves_reachable_tasks_bit_for_bit():
    voltages = [3.0] * 300 + [0.0] * 300
    bare = run(gym.make("sma_gym:SMAArm-v0", task="steps"), voltages)
    governed = run(gym.make("sma_gym:SMAArm-v0", task="steps", reference_governor=True), voltages)
    for (o1, i1), (o2, i2) in zip(bare, governed, strict=True):
        assert o1.tobytes() == o2.tobytes() and np.array_equal(i1["state"], i2["state"])
        assert not i2["reference_governed"]
    assert "reference_governed" not in bare[-1][1]


def test_vector_governor_matches_the_scalar_env():
    scalar = run(gym.make("sma_gym:SMAArm-v0", reference_governor=True, task="sine"), [4.0] * 50)
    vec = SMAArmVectorEnv(num_envs=2, reference_governor=True, task="sine")
    obs, info = vec.reset(seed=3)
    got = [(obs[0], info["reference_requested"][0], info["reference_governed"][0])]
    for _ in range(50):
        obs, _, _, _, info = vec.step(np.full((2, 1), 4.0, np.float32))
        got.append((obs[0], info["reference_requested"][0], info["reference_governed"][0]))
    for (o, i), (vo, requested, flag) in zip(scalar, got, strict=True):
        assert o.tobytes() == vo.tobytes()
        assert (i["reference_requested"], i["reference_governed"]) == (requested, flag)


def test_governor_flag_is_checked():
    with pytest.raises(TypeError, match="reference_governor"):
        gym.make("sma_gym:SMAArm-v0", reference_governor="yes")
