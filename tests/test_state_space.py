"""controllers.design_model.state_space: the design model exported to python-control."""

import math

import control
import numpy as np
import pytest

from controllers.design_model import linearise, operating_point, state_space
from controllers.state_feedback import DEFAULT_Q, DEFAULT_R, LQR, N_DESIGN
from sma_gym.env import SMAArmEnv
from sma_gym.params import SMAArmParams


def test_dlqr_on_the_exported_model_gives_the_lqr_gains():
    p, dt = SMAArmParams(), 0.01
    lqr = LQR.from_env(SMAArmEnv(params=p), guard=None)
    Q, R = np.diag(DEFAULT_Q), np.array([[DEFAULT_R]])
    for d in lqr.designs:
        sysd = state_space(p, d.theta, branch=d.branch, dt=dt, reduced=True)
        assert sysd.dt == dt and sysd.state_labels == ["theta", "omega", "T"]
        # the LQR's integrator of the angle error, z_{k+1} = z_k + dt θ_k, appended
        Phi = np.zeros((N_DESIGN, N_DESIGN))
        Phi[:3, :3], Phi[3, 0], Phi[3, 3] = sysd.A, dt, 1.0
        Gamma = np.vstack([sysd.B, [[0.0]]])
        K, _, _ = control.dlqr(Phi, Gamma, Q, R, method="scipy")
        np.testing.assert_allclose(K, d.K, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("branch", ["heating", "cooling"])
def test_continuous_model_has_named_signals_and_the_linearisation_eigenvalues(branch):
    p = SMAArmParams()
    sys = state_space(p, 0.0, branch=branch)
    assert sys.isctime() and sys.state_labels == ["theta", "omega", "T", "sigma"]
    assert sys.input_labels == ["u"] and sys.output_labels == ["theta"]
    A, _ = linearise(p, operating_point(p, 0.0, branch))
    eig = np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(np.sort_complex(sys.poles()), eig, rtol=1e-12)
    # the same point given as an OperatingPoint
    same = state_space(p, op=operating_point(p, 0.0, branch))
    np.testing.assert_array_equal(same.A, sys.A)


def test_transfer_function_and_bode_run_on_the_exported_model():
    sysd = state_space(dt=0.01, reduced=True)
    tf = control.ss2tf(sysd)  # scipy.signal.ss2tf where slycot is absent
    assert tf.dt == 0.01 and tf.ninputs == 1 and tf.noutputs == 1
    sys = state_space(reduced=True)
    response = control.frequency_response(sys, np.logspace(-3, 1, 20))
    mag = np.abs(np.asarray(response.complex)).ravel()
    # θ per V² at low frequency: the reduced model's DC gain, ≈ a few degrees per V² in the band
    assert mag[0] == pytest.approx(abs(control.dcgain(sys)), rel=1e-2)
    assert np.all(np.diff(mag[-8:]) < 0)  # rolls off above the thermal and arm modes
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    control.bode_plot(response)
    plt.close("all")


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="dt must be"):
        state_space(dt=-0.01)
    with pytest.raises(ValueError, match="branch must be"):
        state_space(theta=0.0, branch="up")
    p = SMAArmParams()
    with pytest.raises(ValueError, match="not both"):
        state_space(p, 0.0, op=operating_point(p, 0.0, "heating"))
    assert math.isfinite(float(control.dcgain(state_space(p, reduced=True))))
