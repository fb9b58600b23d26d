"""Domain randomisation: the box is checked, and every draw is a plant the env can run."""

import dataclasses

import numpy as np
import pytest

from sma_gym import SMAArmEnv, SMAArmParams, physics, statics
from sma_gym.randomization import MIN_ACCEPTANCE, acceptance, check_randomize, draw_params
from sma_gym.vector_env import SMAArmVectorEnv

P = SMAArmParams()
TEMPERATURES = ("T_amb", "A_s0", "A_f", "M_s", "M_f", "T_max")


def box(fraction, fields):
    """±fraction around the defaults (a zero default gives (0, 0))."""
    return {f: tuple(sorted(getattr(P, f) * (1.0 + s * fraction) for s in (-1, 1))) for f in fields}


NON_TEMPERATURE = box(0.2, [f.name for f in dataclasses.fields(P) if f.name not in TEMPERATURES])
EVERY_FIELD = box(0.2, [f.name for f in dataclasses.fields(P)])


@pytest.mark.parametrize(
    ("bad", "error", "match"),
    [
        ({"h0": "12"}, TypeError, r"randomize\['h0'\] .*pair of real numbers, got '12'"),
        ({"h0": 12.0}, TypeError, r"randomize\['h0'\] must be a \(low, high\) pair"),
        ({"h0": ("1", "2")}, TypeError, r"randomize\['h0'\] .* real numbers"),
        ({"h0": (True, 2.0)}, TypeError, r"randomize\['h0'\]"),
        ({"h0": {15.0, 30.0}}, TypeError, r"randomize\['h0'\]"),
        ({"h0": (1.0, 2.0, 3.0)}, ValueError, r"randomize\['h0'\] must be a \(low, high\) pair, got 3"),
        ({"h0": (30.0, 15.0)}, ValueError, r"randomize\['h0'\] must have low <= high, got \(30.0, 15.0\)"),
        ({"h0": (15.0, np.inf)}, ValueError, r"randomize\['h0'\] must be finite"),
        ({"h00": (15.0, 30.0), 3: (0, 1)}, ValueError, r"unknown SMAArmParams field\(s\) \['h00', 3\]"),
        ([("h0", (15.0, 30.0))], TypeError, "randomize must be a dict"),
    ],
)
def test_a_box_that_is_not_pairs_of_reals_is_refused(bad, error, match):
    with pytest.raises(error, match=match):
        SMAArmEnv(randomize=bad)


def test_pairs_may_be_lists_arrays_and_numpy_scalars():
    env = SMAArmEnv(randomize={"h0": [15, 30], "k_s": np.array([0.08, 0.12]), "b": (np.float32(0.02), 0.04)})
    assert env.randomize == {"b": (float(np.float32(0.02)), 0.04), "h0": (15.0, 30.0), "k_s": (0.08, 0.12)}


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ({"A_f": (50.0, 60.0)}, r"0.0% of 200 draws are valid.*A_f > A_s0 \(A_s0, A_f\) in 100%"),
        ({"A_s0": (60.0, 100.0), "A_f": (60.0, 63.0)}, r" [1-4]\.\d% of 200 .*A_f > A_s0 \(A_s0, A_f\) in 9"),
        ({"c_s": (1.5, 3.0)}, r"joint damping within the RK4 bound \(b, c_s, J\) in 100%"),
        ({"d": (-1e-3, 0.0)}, r"d > 0 \(d\) in 100%"),
        ({"theta_s0": (3.0, 6.0)}, r"sigma_cold > 0 \(theta_cold, theta_s0"),
    ],
)
def test_a_box_with_too_few_valid_sets_is_refused_naming_the_fields(bad, match):
    with pytest.raises(ValueError, match=match):
        SMAArmEnv(randomize=bad)
    with pytest.raises(ValueError, match=match):
        SMAArmVectorEnv(2, randomize=bad)


def test_a_box_partly_outside_the_valid_set_draws_only_valid_sets_uniformly():
    share, failures = acceptance(P, (("A_f", (60.0, 90.0)),), 1e-3, 0.05)
    assert share == pytest.approx(22 / 30, abs=0.1) and failures[0][0][0] == "A_f > A_s0"
    rng = np.random.default_rng(1)
    drawn = np.array([draw_params(P, {"A_f": (60.0, 90.0)}, 1e-3, 0.05, rng)[0].A_f for _ in range(2000)])
    assert drawn.min() > 68.0 + 0.58 and drawn.max() < 90.0  # A_f > A_s0 and its band wide enough
    # uniform over the valid part: each fifth of (68.6, 90) holds a fifth of the draws
    counts = np.histogram(drawn, bins=5, range=(68.0 + 0.5855, 90.0))[0]
    assert np.all(np.abs(counts - 400) < 80)


def test_the_draw_is_the_documented_scheme_and_uses_only_the_parameter_seed():
    """First try: one uniform per field in sorted order from child seed 0 of the reset; a rejected
    try draws again from the same child generator, so reference and noise streams are untouched."""
    ranges = {"k_s": (0.08, 0.12), "h0": (15.0, 30.0), "A_f": (60.0, 90.0)}
    env, plain = SMAArmEnv(randomize=ranges), SMAArmEnv()
    rejected = 0
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        obs_plain, _ = plain.reset(seed=seed)
        param_seed = np.random.default_rng(np.random.SeedSequence(seed)).integers(0, 2**63, size=3)[0]
        rng = np.random.default_rng(param_seed)
        first = {name: rng.uniform(*ranges[name]) for name in sorted(ranges)}
        if first["A_f"] > 68.5855:
            assert dataclasses.asdict(env.episode_params) == dataclasses.asdict(P.replace(**first))
        else:
            rejected += 1
            assert env.episode_params.A_f > 68.5855
        # the noise stream does not depend on the parameter draw
        assert obs[0] == obs_plain[0] and info["state"][0] == P.theta_cold
        assert env.np_random.bit_generator.state == plain.np_random.bit_generator.state
    assert rejected >= 3


def test_vector_arms_draw_what_scalar_envs_draw_with_rejections():
    ranges = {"A_f": (60.0, 90.0), "h0": (15.0, 30.0)}
    vec = SMAArmVectorEnv(4, randomize=ranges, episode_seconds=0.02)
    vec.reset(seed=10)
    for _ in range(6):  # two autoresets per arm
        vec.step(np.full((4, 1), 5.0))
    scalars = [SMAArmEnv(randomize=ranges, episode_seconds=0.02) for _ in range(4)]
    for i, env in enumerate(scalars):
        env.reset(seed=10 + i)
        env.reset()
        env.reset()
        assert env.episode_params == vec.episode_params[i]


def test_the_acceptance_verdict_is_fixed_and_cached():
    key = tuple(NON_TEMPERATURE.items())
    assert acceptance(P, key, 1e-3, 0.05) is acceptance(P, key, 1e-3, 0.05)
    borderline = (("A_f", (60.0, 64.0)), ("A_s0", (60.0, 100.0)))  # about 5 % valid
    first = acceptance(P, borderline, 1e-3, 0.05)
    acceptance.cache_clear()
    assert acceptance(P, borderline, 1e-3, 0.05) == first  # from the fixed pilot seed, not by chance
    assert check_randomize(NON_TEMPERATURE, P, 1e-3, 0.05) == dict(sorted(NON_TEMPERATURE.items()))
    assert acceptance(P, key, 1e-3, 0.05)[0] >= MIN_ACCEPTANCE


def test_draws_of_the_non_temperature_box_run_the_plant_finite():
    """200 drawn plants, 2 s at 5 V then 2 s at 0 V, no over-temperature stop: always finite."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        p, reachable = draw_params(P, NON_TEMPERATURE, 1e-3, 0.05, rng)
        core = p.plant_vector()
        x = p.cold_state()
        mem = physics.initial_memories(x, core)
        for volts in (p.V_max, 0.0):
            physics.advance(x, mem, volts, 2000, 1e-3, core)
            assert np.isfinite(x).all() and 0.0 <= x[4] <= 1.0
        assert -np.pi < reachable[0] < reachable[1] < np.pi


def test_a_long_stroke_never_fails_inside_scipy():
    """±30 % on every non-temperature field: some hot angles lie past the old (−π/2, π/2) bracket."""
    rng = np.random.default_rng(0)
    wide = box(0.3, list(NON_TEMPERATURE))
    hot = [statics.hot_angle(draw_params(P, wide, 1e-3, 0.05, rng)[0]) for _ in range(4000)]
    assert max(hot) > np.pi / 2


def _scalar_resets(ranges, n):
    env = SMAArmEnv(randomize=ranges, episode_seconds=0.02, task="setpoint")
    for seed in range(n):
        env.reset(seed=seed)
        for _ in range(2):
            env.step(np.array([env.episode_params.V_max], dtype=np.float32))
    return env


def _vector_resets(ranges, n, num_envs=16):
    """Native vector env, NEXT_STEP autoresets: episodes of 2 steps, so every third step resets."""
    env = SMAArmVectorEnv(num_envs, randomize=ranges, episode_seconds=0.02, task="setpoint")
    env.reset(seed=0)
    resets, rng = num_envs, np.random.default_rng(0)
    while resets < n:
        *_, terminated, truncated, _ = env.step(rng.uniform(0.0, 6.0, size=(num_envs, 1)))
        resets += int(np.sum(terminated | truncated))
    return env


@pytest.mark.parametrize("ranges", [NON_TEMPERATURE, EVERY_FIELD], ids=["non-temperature", "every-field"])
def test_a_20_percent_box_survives_1000_resets_scalar_and_vector(ranges):
    env = _scalar_resets(ranges, 1000)
    assert env.episode_params != P
    vec = _vector_resets(ranges, 1000)
    assert len(set(vec.episode_params)) == 16


@pytest.mark.slow
@pytest.mark.parametrize("ranges", [NON_TEMPERATURE, EVERY_FIELD], ids=["non-temperature", "every-field"])
def test_a_20_percent_box_survives_10000_resets_scalar_and_vector(ranges):
    _scalar_resets(ranges, 10_000)
    _vector_resets(ranges, 10_000)
