"""Fault semantics (2.12): onset, sequence, gain and bias together, per actuator — alone and in the loop."""

import math

import casadi as ca
import numpy as np
import pytest

from gpsafe.faults import ActuatorFault, FaultModel
from gpsafe.sim import ControlOutput, ScipyPlant, simulate
from gpsafe.systems import ControlAffineSystem


def _integrator(m=1):
    x = ca.SX.sym("x", m)
    u = ca.SX.sym("u", m)
    return ControlAffineSystem(x, u, ca.SX.zeros(m), ca.SX.eye(m), name="integrator")


class Constant:
    def __init__(self, u):
        self.u = np.atleast_1d(np.asarray(u, dtype=float))

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(self.u.copy(), {})


def test_onset_is_inclusive_and_gain_and_bias_combine():
    fm = FaultModel([ActuatorFault(2.0, gain=0.6, bias=0.3)], n_inputs=1)
    np.testing.assert_allclose(fm.apply(1.999, [2.0]), [2.0])
    np.testing.assert_allclose(fm.apply(2.0, [2.0]), [0.6 * 2.0 + 0.3])
    np.testing.assert_allclose(fm.apply(50.0, [-1.0]), [-0.6 + 0.3])
    assert fm.active(1.0).tolist() == [-1] and fm.active(2.0).tolist() == [0]


def test_chapter3_bias_sequence_switches_at_7_5():
    fm = FaultModel(
        [
            ActuatorFault(1.0, bias=lambda t: 0.5 * math.cos(t)),
            ActuatorFault(7.5, bias=lambda t: 0.3 * math.cos(t)),
        ],
        n_inputs=1,
    )
    for t, expected in [
        (0.5, 0.0),
        (1.0, 0.5 * math.cos(1.0)),
        (7.49, 0.5 * math.cos(7.49)),
        (7.5, 0.3 * math.cos(7.5)),
        (12.0, 0.3 * math.cos(12.0)),
    ]:
        theta, bias = fm.gain_bias(t)
        assert theta[0] == 1.0
        assert bias[0] == pytest.approx(expected, abs=1e-15)
    assert fm.breakpoints(0.0, 15.0) == [1.0, 7.5]
    assert fm.breakpoints(1.0, 7.5) == []  # strictly inside only


def test_temporary_fault_gives_way_to_the_one_it_replaced():
    fm = FaultModel([ActuatorFault(1.0, gain=0.8), ActuatorFault(3.0, gain=0.2, end=5.0)], n_inputs=1)
    assert [fm.gain_bias(t)[0][0] for t in (0.0, 2.0, 3.0, 4.99, 5.0, 9.0)] == [1.0, 0.8, 0.2, 0.2, 0.8, 0.8]
    assert fm.breakpoints(0.0, 10.0) == [1.0, 3.0, 5.0]


def test_per_actuator_by_name_and_index_time_varying_gain_and_casadi_bias():
    t = ca.SX.sym("t")
    fm = FaultModel(
        [
            ActuatorFault(1.0, gain=lambda s: 1.0 - 0.1 * s, inputs=["u2"]),
            ActuatorFault(2.0, bias=0.2 * ca.sin(t), inputs=0),
        ],
        n_inputs=2,
        input_names=("u1", "u2"),
    )
    np.testing.assert_allclose(fm.apply(0.5, [1.0, 1.0]), [1.0, 1.0])
    np.testing.assert_allclose(fm.apply(1.5, [1.0, 2.0]), [1.0, (1.0 - 0.15) * 2.0])
    np.testing.assert_allclose(fm.apply(3.0, [1.0, 2.0]), [1.0 + 0.2 * math.sin(3.0), (1.0 - 0.3) * 2.0])
    assert fm.time_varying


def test_vector_gain_for_a_two_input_fault():
    fm = FaultModel([ActuatorFault(0.0, gain=[0.7, 0.6], bias=[0.2, -0.1])], n_inputs=2)
    np.testing.assert_allclose(fm.apply(1.0, [1.0, 2.0]), [0.9, 1.1])


@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ([ActuatorFault(1.0, gain=0.5), ActuatorFault(1.0, bias=1.0)], "ambiguous"),
        ([ActuatorFault(1.0, gain=[0.5, 0.5, 0.5])], "expected 1 or 2"),
        ([ActuatorFault(1.0, bias=lambda t: [1.0, 2.0, 3.0])], "expected 2"),
        ([ActuatorFault(1.0, gain=lambda t: math.nan)], "not finite"),
        ([ActuatorFault(1.0, inputs=["nope"])], "unknown input"),
        ([ActuatorFault(1.0, inputs=[5])], "out of range"),
        ([ActuatorFault(1.0, inputs=[0, 0])], "distinct"),
    ],
)
def test_bad_fault_definitions_are_refused_up_front(faults, message):
    with pytest.raises(ValueError, match=message):
        FaultModel(faults, n_inputs=2, input_names=("u1", "u2"))


def test_bad_onset_and_end():
    with pytest.raises(ValueError, match="onset"):
        ActuatorFault(math.nan)
    with pytest.raises(ValueError, match="end"):
        ActuatorFault(2.0, end=1.0)


def test_off_grid_onset_in_the_loop_matches_the_hand_solution():
    """ẋ = u, u = 1 commanded; fault θ = 0.5, Δu = 0.2 from t_F = 0.55 (between control instants)."""
    plant = ScipyPlant(_integrator())
    traj = simulate(plant, Constant(1.0), 1.0, 0.1, x0=[0.0], faults=ActuatorFault(0.55, gain=0.5, bias=0.2))
    t = traj.t
    expected = np.where(t <= 0.55, t, 0.55 + (t - 0.55) * (0.5 + 0.2))
    np.testing.assert_allclose(traj["x.x1"], expected, atol=1e-10)
    np.testing.assert_array_equal(traj["u_cmd.u1"][:-1], 1.0)
    applied = traj["u.u1"][:-1]
    np.testing.assert_allclose(applied, np.where(t[:-1] >= 0.55, 0.7, 1.0))  # sampled at the row time
    np.testing.assert_allclose(traj["fault.theta.u1"][:-1], np.where(t[:-1] >= 0.55, 0.5, 1.0))


def test_time_varying_bias_is_held_per_piece_and_converges_with_substeps():
    """u = 0 and Δu = cos t from 0: the plant integrates the left Riemann sum of cos over the pieces."""
    T, dt = 1.0, 0.1
    errors = []
    for substeps in (1, 4):
        plant = ScipyPlant(_integrator())
        traj = simulate(
            plant, Constant(0.0), T, dt, x0=[0.0], faults=ActuatorFault(0.0, bias=np.cos), substeps=substeps
        )
        h = dt / substeps
        left_sum = sum(math.cos(j * h) * h for j in range(round(T / h)))
        assert traj["x.x1"][-1] == pytest.approx(left_sum, abs=1e-10)
        errors.append(abs(traj["x.x1"][-1] - math.sin(T)))
    assert errors[1] < errors[0] / 3  # first order in the piece length


def test_two_input_plant_fault_on_one_actuator_only():
    plant = ScipyPlant(_integrator(2))
    traj = simulate(
        plant,
        Constant([1.0, 1.0]),
        1.0,
        0.25,
        x0=[0.0, 0.0],
        faults=[ActuatorFault(0.5, gain=0.0, inputs=["u2"])],
    )
    assert traj["x.x1"][-1] == pytest.approx(1.0, abs=1e-10)
    assert traj["x.x2"][-1] == pytest.approx(0.5, abs=1e-10)


def test_fault_model_for_the_wrong_number_of_inputs_is_refused():
    plant = ScipyPlant(_integrator(1))
    with pytest.raises(ValueError, match="2 input"):
        simulate(
            plant, Constant(1.0), 1.0, 0.1, x0=[0.0], faults=FaultModel([ActuatorFault(0.1)], n_inputs=2)
        )
