"""Property tests: random voltage sequences, long 5 V holds included, keep the plant sane."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sma_gym import SMAArmEnv

# a voltage and how many control steps (10 ms) it is held
segments = st.lists(
    st.tuples(st.floats(-1.0, 6.0, allow_nan=False), st.integers(1, 400)),
    min_size=1,
    max_size=12,
)


@settings(max_examples=40, deadline=None)
@given(segments=segments, seed=st.integers(0, 2**31 - 1), long_hold=st.booleans())
def test_random_voltage_sequences_stay_physical(segments, seed, long_hold):
    env = SMAArmEnv(task="steps", randomize={"h0": (15.0, 40.0), "T_amb": (15.0, 35.0)})
    _, info = env.reset(seed=seed)
    if long_hold:
        segments = [*segments, (5.0, 1000)]
    t_max = env.episode_params.T_max
    for voltage, n in segments:
        for _ in range(n):
            obs, reward, terminated, truncated, info = env.step(np.array([voltage], dtype=np.float32))
            x = info["state"]
            assert np.all(np.isfinite(x)) and np.all(np.isfinite(obs)) and np.isfinite(reward)
            assert 0.0 <= x[4] <= 1.0
            assert np.isfinite(info["martensite_rate"])
            assert 0.0 <= info["voltage"] <= 5.0
            assert terminated == (x[2] > t_max)
            assert env.observation_space.contains(obs)
            if terminated or truncated:
                return
    if long_hold:
        raise AssertionError("a 10 s hold at 5 V must end the episode on over-temperature")
