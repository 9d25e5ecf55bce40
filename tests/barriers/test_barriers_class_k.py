"""Class-K forms (4.23)-(4.25), sign-preserving variants, SX gains, user callables."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.barriers import HOCBF, as_class_k, compile_terms, custom, linear, quadratic, sqrt
from gpsafe.systems import ParameterSet, acc_ch4

S = ca.SX.sym("s")


def _num(alpha, values):
    fn = ca.Function("a", [S], [alpha(S)])
    return np.array([float(fn(v)) for v in values])


POS = np.array([0.0, 0.1, 1.0, 3.7])
NEG = -POS[1:]


def test_thesis_forms_on_nonnegative_arguments():
    k = 1.7
    np.testing.assert_allclose(_num(linear(k), POS), k * POS)
    np.testing.assert_allclose(_num(quadratic(k, sign_preserving=False), POS), (k * POS) ** 2)
    np.testing.assert_allclose(_num(sqrt(k, sign_preserving=False), POS), np.sqrt(k * POS))
    # sign-preserving variants agree with the thesis forms where those are class K
    np.testing.assert_allclose(_num(quadratic(k), POS), (k * POS) ** 2)
    np.testing.assert_allclose(_num(sqrt(k), POS), np.sqrt(k * POS))


def test_sign_preserving_variants_are_odd_and_increasing():
    k = 0.6
    for alpha in (linear(k), quadratic(k), sqrt(k)):
        np.testing.assert_allclose(_num(alpha, NEG), -_num(alpha, -NEG))
        grid = np.linspace(-5, 5, 41)
        assert np.all(np.diff(_num(alpha, grid)) > 0)
    # the literal thesis forms are not extended class K: wrong sign / NaN below zero
    assert np.all(_num(quadratic(k, sign_preserving=False), NEG) > 0)
    assert np.all(np.isnan(_num(sqrt(k, sign_preserving=False), NEG)))


def test_symbolic_gain_is_a_packed_parameter():
    pm = acc_ch4()
    P = ParameterSet(pm.objective_params)
    k1 = P.add("k1", 0.5)
    bar = HOCBF(pm.nominal, pm.safety["distance"], [linear(k1), linear(1.0)], params=P, name="d")
    ct = compile_terms(pm.nominal, [bar])
    assert "k1" in ct.param_names
    x = np.array([15.0, 30.0])
    b1 = ct.evaluate(x)["d.beta"][1]
    ct.set_params(k1=2.0)
    b1b = ct.evaluate(x)["d.beta"][1]
    np.testing.assert_allclose(b1b - b1, (2.0 - 0.5) * (30 - 10))


def test_user_callable_and_coercion():
    cubic = custom(lambda s: s**3 + s, name="cubic")
    np.testing.assert_allclose(_num(cubic, [2.0]), [10.0])
    assert as_class_k(3.0).name == "linear(3.0)"
    assert as_class_k(cubic) is cubic
    np.testing.assert_allclose(_num(as_class_k(lambda s: 2 * s), [1.5]), [3.0])
    with pytest.raises(TypeError):
        as_class_k("linear")
