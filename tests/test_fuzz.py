"""Fuzz: whatever a user hands the envs and the observers (constructor keywords, parameters,
randomisation boxes, reset options, actions, observer tunings and inputs) either works or raises
ValueError/TypeError whose message names what was wrong, raised by this project's code (never
from inside scipy, numba or numpy); the state never becomes non-finite.

Each property runs a few dozen examples by default; ``pytest -m slow tests/test_fuzz.py`` runs
each with many more. Both are derandomised (the same examples every run).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Mapping

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from observers import ESTIMATORS, make_estimator
from observers.vector import BatchedObserver
from observers.wrapper import OBSERVER_KEYWORDS, make_estimated_env
from sma_gym import TASKS, SMAArmParams
from sma_gym.env import SMAArmEnv
from sma_gym.params import POSITIVE_FIELDS
from sma_gym.statics import constitutive_stress
from sma_gym.vector_env import SMAArmVectorEnv

FAST, LONG = 25, 1500  # examples per property: default run, `-m slow`
FOREIGN = ("scipy", "numba", "numpy")
NOMINAL = SMAArmParams()
FIELDS = tuple(f.name for f in dataclasses.fields(SMAArmParams))
TEMPERATURES = ("T_amb", "A_s0", "A_f", "M_s", "M_f", "T_max")
KEYWORDS = tuple(name for name in inspect.signature(SMAArmEnv.__init__).parameters if name != "self")


def refused(exc: BaseException, *names: str) -> None:
    """``exc`` is a ValueError/TypeError, raised by this project's code, naming one of ``names``."""
    if not isinstance(exc, (ValueError, TypeError)):
        raise exc
    tb = exc.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    module = tb.tb_frame.f_globals.get("__name__", "")
    assert not module.startswith(FOREIGN), f"raised inside {module}: {exc!r}"
    message = str(exc).lower()
    assert any(name.lower() in message for name in names), f"{exc!r} names none of {names}"
    event(f"refused: {type(exc).__name__}")


def named(kwargs: Mapping) -> tuple[str, ...]:
    """The keywords of ``kwargs`` and the keys of its dict values (fields of params, reward, …)."""
    keys = [str(k) for k in kwargs]
    for value in kwargs.values():
        if isinstance(value, Mapping):
            keys += [str(k) for k in value]
    return tuple(keys)


def finite_episode(env, volts, seed: int = 0, reset: bool = True) -> None:
    """Step ``env`` (reset first if ``reset``) through ``volts``, resetting at episode ends; the
    true state, observation and reward stay finite and the over-limit flags match the state."""
    if reset:
        env.reset(seed=seed)
    for v in volts:
        obs, reward, terminated, truncated, info = env.step(np.array([v], dtype=np.float32))
        x, p = info["state"], env.unwrapped.episode_params
        assert np.isfinite(x).all() and np.isfinite(obs).all() and math.isfinite(reward), x
        assert info["over_stress"] == (x[3] > p.sigma_max) and info["over_temperature"] == (x[2] > p.T_max)
        if terminated or truncated:
            env.reset()


# --- strategies -------------------------------------------------------------------------------
DTYPES = st.one_of(
    hnp.floating_dtypes(),
    hnp.integer_dtypes(),
    hnp.boolean_dtypes(),
    hnp.unicode_string_dtypes(max_len=3),
    hnp.complex_number_dtypes(),
)
ARRAYS = hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=2))
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**25), 10**25),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.binary(max_size=3),
    st.lists(st.floats(-10.0, 10.0), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.sampled_from([np.float32(0.02), np.int64(3), np.bool_(True), np.float64(-0.5), 1j, object()]),
    ARRAYS,
)


def mostly(valid: st.SearchStrategy, junk: st.SearchStrategy = JUNK) -> st.SearchStrategy:
    """``valid`` nine times in ten, else ``junk``."""
    return st.integers(0, 9).flatmap(lambda k: junk if k == 0 else valid)


# a voltage held for some control steps: long 5 V holds overheat and overstress the wire
VOLTS = st.lists(
    st.tuples(st.floats(-1.0, 6.0), st.integers(1, 150)), min_size=1, max_size=4
).map(lambda segments: [v for v, n in segments for _ in range(n)])
PLAUSIBLE = {
    "params": st.sampled_from([None, {"h0": 30.0}, NOMINAL, {"m_load": 0.02, "k_s": 0.12}]),
    "dt": st.sampled_from([0.01, 0.02, 0.005, np.float64(0.03)]),
    "sim_dt": st.sampled_from([0.001, 0.0005]),
    "task": st.sampled_from(sorted(TASKS)),
    "episode_seconds": st.sampled_from([None, 0.5, 2.0]),
    "measurement_noise_std": st.sampled_from([0.0, 1e-3, np.float32(0.01)]),
    "randomize": st.sampled_from([None, {"h0": (15.0, 30.0)}]),
    "reward": st.sampled_from([None, {"power": 0.1}]),
    "terminate_on_over_temperature": st.sampled_from([True, False, np.bool_(True)]),
    "render_mode": st.sampled_from([None, "rgb_array"]),
    "max_episode_steps": st.sampled_from([None, 50, 3000]),
}
ENV_KWARGS = st.fixed_dictionaries(
    {}, optional={name: mostly(PLAUSIBLE[name]) if name in PLAUSIBLE else JUNK for name in KEYWORDS}
)


def around(name: str) -> st.SearchStrategy:
    """A value of SMAArmParams field ``name``: its default scaled by a factor in [-3, 3], an
    extreme, or junk."""
    value = getattr(NOMINAL, name)
    extremes = st.sampled_from([0.0, -1.0, 1e-12, 1e12, 1.9, 0.008, 5.0, -300.0, 68.0])
    return mostly(st.one_of(st.floats(0.3, 3.0).map(lambda f: value * f), extremes, st.floats(-3.0, 3.0)))


PARAMS = st.lists(st.sampled_from(FIELDS), min_size=1, max_size=3, unique=True).flatmap(
    lambda names: st.fixed_dictionaries({name: around(name) for name in names})
)


@st.composite
def boxes(draw) -> dict:
    """A randomisation box: ±(0–35) % around the default on some fields, sometimes junk."""
    names = draw(st.lists(st.sampled_from(FIELDS), min_size=1, max_size=len(FIELDS), unique=True))
    box = {}
    for name in names:
        value, share = getattr(NOMINAL, name), draw(st.floats(0.0, 0.35))
        box[name] = draw(mostly(st.just(tuple(sorted((value * (1 - share), value * (1 + share)))))))
    return box


@st.composite
def states(draw) -> object:
    """A reset state: on the constitutive law (θ, T, ξ drawn), perturbed, arbitrary or junk."""
    theta, T = draw(st.floats(-1.0, 1.5)), draw(st.floats(-300.0, 200.0))
    xi = draw(st.floats(-0.5, 1.5))
    sigma = constitutive_stress(theta, min(max(xi, 0.0), 1.0), T, NOMINAL)
    consistent = [theta, draw(st.floats(-5.0, 5.0)), T, sigma, xi]
    return draw(
        st.one_of(
            st.just(consistent),
            st.just([*consistent[:3], sigma + draw(st.floats(-1e8, 1e8)), xi]),
            st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=5, max_size=5),
            JUNK,
        )
    )


OPTIONS = st.one_of(
    st.none(),
    JUNK,
    st.fixed_dictionaries(
        {}, optional={"state": states(), "reference": mostly(st.floats(-4.0, 4.0)), "colour": JUNK}
    ),
)
ACTIONS = st.one_of(
    JUNK,
    hnp.arrays(DTYPES, st.sampled_from([(1,), (), (2,), (1, 1)])),
    hnp.arrays(np.float32, (1,), elements=st.floats(-10.0, 10.0, width=32)),
)
VECTOR_ACTIONS = st.one_of(
    JUNK,
    hnp.arrays(DTYPES, st.sampled_from([(2, 1), (2,), (1, 1), (2, 2)])),
    hnp.arrays(np.float64, (2, 1), elements=st.floats(-10.0, 10.0)),
)
TUNING = {
    "Q": mostly(st.lists(st.floats(0.0, 1e12), min_size=4, max_size=5)),
    "R": mostly(st.floats(1e-12, 1.0)),
    "P0": mostly(st.lists(st.floats(0.0, 1e15), min_size=4, max_size=5)),
    "n_substeps": mostly(st.one_of(st.none(), st.integers(1, 40))),
    "gate": mostly(st.floats(0.0, 1e3)),
    "max_rejections": mostly(st.integers(1, 10)),
    "rho": mostly(st.one_of(st.floats(0.0, 30.0), st.just(1e9))),
    "epsilon": mostly(st.floats(1e-9, 10.0)),
}
OBSERVER_INPUTS = st.lists(
    st.tuples(
        mostly(st.one_of(st.floats(-10.0, 10.0), st.just(1e6))),
        mostly(st.floats(-1.0, 2.0)),
    ),
    min_size=1,
    max_size=30,
)


def fuzz_tests(prop: Callable, strategies: dict, examples: tuple[dict, ...] = ()) -> tuple:
    """The property ``prop`` as a default-run test and a ``slow`` one with many more examples."""

    def build(n: int):
        test = given(**strategies)(prop)
        for ex in examples:
            test = example(**ex)(test)
        checks = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
        # derandomize: the same examples on every run, so that CI passes or fails for a reason
        return settings(max_examples=n, deadline=None, derandomize=True, suppress_health_check=checks)(test)

    return build(FAST), pytest.mark.slow(build(LONG))


# --- the properties ---------------------------------------------------------------------------
def constructor_keywords(kwargs, volts):
    try:
        env = SMAArmEnv(**kwargs)
    except Exception as exc:  # refused() re-raises anything but ValueError/TypeError
        refused(exc, *named(kwargs))
        return
    finite_episode(env, volts[:50])


test_constructor_keywords, test_constructor_keywords_long = fuzz_tests(
    constructor_keywords,
    {"kwargs": ENV_KWARGS, "volts": VOLTS},
    (
        {"kwargs": {"terminate_on_over_temperature": "no"}, "volts": [1.0]},
        {"kwargs": {"randomize": {"h0": "12"}}, "volts": [1.0]},
        {"kwargs": {"dt": 1e300}, "volts": [1.0]},
        {"kwargs": {"task": ["steps"]}, "volts": [1.0]},
        {"kwargs": {"max_episode_steps": 10**25}, "volts": [1.0]},  # no 8e25-byte reference table
        {"kwargs": {"episode_seconds": 1e300}, "volts": [1.0]},
    ),
)


def plant_parameters(overrides, volts, seed):
    try:
        env = SMAArmEnv(params=overrides, task="hold")
    except Exception as exc:
        refused(exc, *overrides)
        return
    finite_episode(env, volts, seed)


test_plant_parameters, test_plant_parameters_long = fuzz_tests(
    plant_parameters,
    {"overrides": PARAMS, "volts": VOLTS, "seed": st.integers(0, 2**31 - 1)},
    tuple(
        {"overrides": overrides, "volts": [5.0] * 300 + [0.0] * 50, "seed": 0}
        for overrides in (
            {"c_s": 1.9},
            {"c_p": 0.008},
            {"J": 1e-12},
            {"theta_s0": 5.0},
            {"T_amb": -300.0},
            {"T_amb": 68.0},
            {"T_max": 25.0},
        )
    ),
)


def randomisation(box, volts, seed):
    try:
        env = SMAArmEnv(randomize=box, task="setpoint")
    except Exception as exc:
        refused(exc, "randomize", *box)
        return
    for k in range(4):  # each reset draws a new parameter set
        finite_episode(env, volts[:80], seed + k)


FIELDS_20 = {n: tuple(sorted((0.8 * getattr(NOMINAL, n), 1.2 * getattr(NOMINAL, n)))) for n in FIELDS}
test_randomisation, test_randomisation_long = fuzz_tests(
    randomisation,
    {"box": boxes(), "volts": VOLTS, "seed": st.integers(0, 2**31 - 1)},
    (
        {"box": FIELDS_20, "volts": [5.0] * 100, "seed": 0},
        {"box": {n: FIELDS_20[n] for n in FIELDS if n not in TEMPERATURES}, "volts": [5.0] * 100, "seed": 1},
        {
            "box": {"E": (57.14e9,) * 2, "Omega": (-1.4546e9,) * 2, "l0": (0.3897,) * 2, "r": (0.00472,) * 2},
            "volts": [5.0] * 100,
            "seed": 0,
        },
        {"box": {"h0": "12"}, "volts": [1.0], "seed": 0},
        {"box": {"h0": 12.0}, "volts": [1.0], "seed": 0},
        {"box": {"h0": (30.0, 15.0)}, "volts": [1.0], "seed": 0},
    ),
)


def reset_options(options, volts):
    env = SMAArmEnv(task="hold")
    try:
        env.reset(seed=0, options=options)
    except Exception as exc:
        refused(exc, "options", "state", "reference", *named(options if isinstance(options, Mapping) else {}))
        return
    finite_episode(env, volts[:100], reset=False)


COLD = list(NOMINAL.cold_state())
test_reset_options, test_reset_options_long = fuzz_tests(
    reset_options,
    {"options": OPTIONS, "volts": VOLTS},
    (
        {"options": {"state": [COLD[0], 0.0, -300.0, COLD[3], 1.0]}, "volts": [1.0]},
        {"options": {"state": [*COLD[:4], 1.5]}, "volts": [1.0]},
        {"options": {"state": [*COLD[:3], 4e8, 1.0]}, "volts": [1.0]},
        {"options": 5, "volts": [1.0]},
    ),
)


def actions(action, vector_action):
    for env, act in ((SMAArmEnv(), action), (SMAArmVectorEnv(2), vector_action)):
        env.reset(seed=0)
        before = env.state
        try:
            *_, info = env.step(act)
        except Exception as exc:
            refused(exc, "action")
            np.testing.assert_array_equal(env.state, before)
        else:
            volts = np.asarray(info["voltage"])
            assert ((volts >= 0.0) & (volts <= NOMINAL.V_max)).all() and np.isfinite(info["state"]).all()


test_actions, test_actions_long = fuzz_tests(
    actions,
    {"action": ACTIONS, "vector_action": VECTOR_ACTIONS},
    tuple(
        {"action": bad, "vector_action": bad}
        for bad in (np.array(["2.0"]), None, {"voltage": 2.0}, np.array([True]), [1e400])
    ),
)


def observer_inputs(name, dt, tuning, inputs):
    try:
        est = make_estimator(name, dt=dt, **tuning)
    except Exception as exc:
        refused(exc, "dt", *tuning)
        return
    batched = BatchedObserver(est, 2)
    for voltage, angle in inputs:
        before = est.estimate
        try:
            est.step(voltage, angle)
        except Exception as exc:
            refused(exc, "voltage", "measured_angle")
            np.testing.assert_array_equal(est.estimate, before)
        assert np.isfinite(est.estimate).all() and np.isfinite(est.P).all()
        try:
            batched.advance([voltage, 1.0], [angle, -0.35])
        except Exception as exc:
            refused(exc, "voltage", "measurement")
        assert np.isfinite(batched.estimate).all()


test_observer_inputs, test_observer_inputs_long = fuzz_tests(
    observer_inputs,
    {
        "name": st.sampled_from(sorted(ESTIMATORS)),
        "dt": mostly(st.sampled_from([0.01, 0.02, 0.05, 0.1])),
        "tuning": st.fixed_dictionaries({}, optional=TUNING),
        "inputs": OBSERVER_INPUTS,
    },
    (
        {"name": "ekf_ui", "dt": 0.01, "tuning": {}, "inputs": [(-5.0, -0.35), (1e6, -0.35)]},
        {"name": "ekf_ui", "dt": 0.01, "tuning": {"rho": 1e9}, "inputs": [(5.0, -0.35)]},
        {"name": "ekf", "dt": 0.03, "tuning": {"n_substeps": 1}, "inputs": [(5.0, -0.35)]},
        {"name": "ekf", "dt": 0.01, "tuning": {"rho": 1.0}, "inputs": [(5.0, -0.35)]},
        {"name": "aekf", "dt": 0.01, "tuning": {}, "inputs": [("2.0", -0.35), (None, {}), (2.0, math.nan)]},
    ),
)


def estimated_env(env_kwargs, observer_kwargs, volts):
    kwargs = {**env_kwargs, **observer_kwargs}
    try:
        env = make_estimated_env(**kwargs)
    except Exception as exc:
        refused(exc, *named(kwargs))
        return
    finite_episode(env, volts[:50])


test_estimated_env, test_estimated_env_long = fuzz_tests(
    estimated_env,
    {
        "env_kwargs": ENV_KWARGS,
        "observer_kwargs": st.fixed_dictionaries(
            {},
            optional={
                "observer": mostly(st.sampled_from(sorted(ESTIMATORS))),
                "observer_params": mostly(st.one_of(st.none(), PARAMS)),
                **{k: v for k, v in TUNING.items() if k in OBSERVER_KEYWORDS},
            },
        ),
        "volts": VOLTS,
    },
    ({"env_kwargs": {}, "observer_kwargs": {"observer": ["ekf"]}, "volts": [1.0]},),
)


# --- refusals that name the field, the value and the bound ------------------------------------
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
COLD_STATE = NOMINAL.cold_state()
OMEGA_MAX = 2 * math.pi / 1e-3  # rad/s at the default sim_dt


def refuses_naming(call: Callable, *words: str) -> str:
    """``call()`` raises a ValueError of this project's code whose message holds every one of
    ``words``; returns the message."""
    with pytest.raises(ValueError) as err:
        call()
    refused(err.value, *words)
    message = str(err.value)
    assert all(word in message for word in words), f"{message!r} lacks one of {words}"
    return message


def outside(bound: float) -> st.SearchStrategy:
    """A finite number beyond ±``bound``, or a non-finite one."""
    beyond = st.floats(min_value=bound, exclude_min=True, allow_infinity=False)
    return st.one_of(beyond, beyond.map(lambda v: -v), NON_FINITE)


def nonpositive_field(name, value):
    message = refuses_naming(lambda: SMAArmParams(**{name: value}), f"SMAArmParams.{name}")
    assert repr(float(value)) in message


test_nonpositive_fields, test_nonpositive_fields_long = fuzz_tests(
    nonpositive_field,
    {
        "name": st.sampled_from(POSITIVE_FIELDS),
        "value": st.one_of(st.floats(max_value=0.0, allow_infinity=False), NON_FINITE),
    },
    ({"name": "sigma_max", "value": -1.0}, {"name": "sigma_max", "value": 0.0}),
)


def non_finite_field(name, value):
    refuses_naming(lambda: SMAArmParams(**{name: value}), f"SMAArmParams.{name}", "finite")


test_non_finite_fields, test_non_finite_fields_long = fuzz_tests(
    non_finite_field, {"name": st.sampled_from(FIELDS), "value": NON_FINITE}
)


def observer_start_temperature(name, temperature):
    est = make_estimator(name)
    x0 = [COLD_STATE[0], 0.0, temperature, COLD_STATE[3]]
    message = refuses_naming(lambda: est.reset(x0=x0), "x0")
    if math.isfinite(temperature):
        assert "T" in message and "-273.15" in message and repr(temperature) in message


test_observer_start_temperature, test_observer_start_temperature_long = fuzz_tests(
    observer_start_temperature,
    {
        "name": st.sampled_from(sorted(ESTIMATORS)),
        "temperature": st.one_of(st.floats(max_value=-273.15, allow_infinity=False), NON_FINITE),
    },
    tuple({"name": name, "temperature": -500.0} for name in sorted(ESTIMATORS)),
)


def reference_beyond_the_observable_angles(reference, vector):
    env = SMAArmVectorEnv(2) if vector else SMAArmEnv()
    message = refuses_naming(lambda: env.reset(seed=0, options={"reference": reference}), "reference")
    assert "[-pi, pi]" in message and repr(reference) in message


test_reference_bound, test_reference_bound_long = fuzz_tests(
    reference_beyond_the_observable_angles,
    {"reference": outside(math.pi), "vector": st.booleans()},
    ({"reference": 10.0, "vector": False}, {"reference": 10.0, "vector": True}),
)


def start_speed(omega, vector):
    env = SMAArmVectorEnv(2) if vector else SMAArmEnv()
    state = [COLD_STATE[0], omega, *COLD_STATE[2:]]
    message = refuses_naming(lambda: env.reset(seed=0, options={"state": state}), "options['state']")
    if math.isfinite(omega):
        assert "ω" in message and "6283.19 rad/s" in message and repr(omega) in message


test_start_speed, test_start_speed_long = fuzz_tests(
    start_speed,
    {"omega": outside(OMEGA_MAX), "vector": st.booleans()},
    (
        {"omega": 1e300, "vector": False},
        {"omega": -1e300, "vector": True},
        {"omega": math.nan, "vector": False},
    ),
)


def wide_float_actions(volts, dtype):
    """An action of any float dtype, np.longdouble too, steps as its float64 value does."""
    results = []
    for action in (np.array([volts], dtype=dtype), np.array([volts], dtype=dtype).astype(np.float64)):
        env = SMAArmEnv()
        env.reset(seed=0)
        *_, info = env.step(action)
        results.append((info["voltage"], info["state"]))
    assert type(results[0][0]) is float and results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])


test_wide_float_actions, test_wide_float_actions_long = fuzz_tests(
    wide_float_actions,
    {
        "volts": st.floats(-10.0, 10.0),
        "dtype": st.sampled_from([np.longdouble, np.float16, np.float32, np.float64]),
    },
    ({"volts": 2.5, "dtype": np.longdouble},),
)
