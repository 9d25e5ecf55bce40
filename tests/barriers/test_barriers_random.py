"""Random polynomial f, g, h: symbolic Lie derivatives against finite differences (numpy-evaluated)."""

import itertools

import casadi as ca
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gpsafe.barriers import lie_derivative, lie_f_chain
from gpsafe.systems import ControlAffineSystem


class Poly:
    """A random polynomial in n variables, evaluable both on SX and on numpy (independently)."""

    def __init__(self, rng, n, degree):
        self.terms = [
            (rng.normal(), e)
            for e in itertools.product(range(degree + 1), repeat=n)
            if sum(e) <= degree and rng.random() < 0.6
        ] or [(rng.normal(), (0,) * n)]

    def sx(self, x):
        out = ca.SX(0)
        for c, e in self.terms:
            mono = ca.SX(c)
            for i, k in enumerate(e):
                mono = mono * x[i] ** k
            out = out + mono
        return out

    def np(self, x):
        return sum(c * np.prod([x[i] ** k for i, k in enumerate(e)]) for c, e in self.terms)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 3), m=st.integers(1, 2))
def test_lie_derivatives_match_finite_differences(seed, n, m):
    rng = np.random.default_rng(seed)
    fp = [Poly(rng, n, 2) for _ in range(n)]
    gp = [[Poly(rng, n, 1) for _ in range(m)] for _ in range(n)]
    hp = Poly(rng, n, 3)
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    f = ca.vertcat(*[p.sx(x) for p in fp])
    g = ca.vertcat(*[ca.horzcat(*[p.sx(x) for p in row]) for row in gp])
    sysm = ControlAffineSystem(x, u, f, g)
    h = hp.sx(x)
    chain = lie_f_chain(sysm, h, 2)
    lgh = lie_derivative(h, x, g)
    fn = ca.Function("t", [x], [chain[1], chain[2], ca.densify(lgh)])

    def f_np(xs):
        return np.array([p.np(xs) for p in fp])

    def g_np(xs):
        return np.array([[p.np(xs) for p in row] for row in gp])

    lfh_fn = ca.Function("lfh", [x], [chain[1]])
    eps = 1e-5
    for _ in range(3):
        xs = rng.uniform(-1, 1, n)
        lf1, lf2, lg = (np.asarray(v).ravel() for v in fn(xs))
        d = f_np(xs)
        fd1 = (hp.np(xs + eps * d) - hp.np(xs - eps * d)) / (2 * eps)
        np.testing.assert_allclose(lf1[0], fd1, rtol=1e-6, atol=1e-7)
        G = g_np(xs)
        fdg = [(hp.np(xs + eps * G[:, j]) - hp.np(xs - eps * G[:, j])) / (2 * eps) for j in range(m)]
        np.testing.assert_allclose(lg, fdg, rtol=1e-6, atol=1e-7)
        fd2 = (float(lfh_fn(xs + eps * d)) - float(lfh_fn(xs - eps * d))) / (2 * eps)
        np.testing.assert_allclose(lf2[0], fd2, rtol=1e-6, atol=1e-7)
