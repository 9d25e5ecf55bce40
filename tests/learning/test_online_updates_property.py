"""Property-based: any sequence of add/remove equals fitting the surviving data from scratch."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpsafe.learning import CompoundGP, GaussianProcess

_POOL = np.random.default_rng(3).uniform(-2, 2, size=(60, 3))
_Y = np.sin(_POOL).sum(axis=1)
_U = np.random.default_rng(4).uniform(-1, 1, size=(60, 2))
_XQ = np.random.default_rng(5).uniform(-2, 2, size=(6, 3))

# an operation is ("add", pool index) or ("remove", position in the current data, mod size)
ops = st.lists(
    st.one_of(
        st.tuples(st.just("add"), st.integers(0, 59)), st.tuples(st.just("remove"), st.integers(0, 10**6))
    ),
    min_size=1,
    max_size=40,
)


def _apply(model, active: list[int], op: tuple[str, int], compound: bool) -> None:
    kind, k = op
    if kind == "add":
        if compound:
            model.add(_POOL[k], _U[k], _Y[k])
        else:
            model.add(_POOL[k], _Y[k])
        active.append(k)
    elif len(active) > 1:
        pos = k % len(active)
        model.remove(pos)
        del active[pos]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=ops)
def test_plain_gp_add_remove_sequence(sequence):
    active = [0, 1, 2]
    gp = GaussianProcess(length_scale=[0.8, 1.0, 1.3], noise_std=0.05).fit(_POOL[active], _Y[active])
    for op in sequence:
        _apply(gp, active, op, compound=False)
    ref = GaussianProcess(length_scale=[0.8, 1.0, 1.3], noise_std=0.05).fit(_POOL[active], _Y[active])
    m, s = gp.predict(_XQ, return_std=True)
    mr, sr = ref.predict(_XQ, return_std=True)
    np.testing.assert_allclose(m, mr, atol=1e-9)
    np.testing.assert_allclose(s, sr, atol=1e-9)
    assert abs(gp.log_marginal_likelihood() - ref.log_marginal_likelihood()) < 1e-8


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=ops)
def test_compound_gp_add_remove_sequence(sequence):
    active = [0, 1, 2]
    params = dict(n_inputs=2, f_length_scale=1.0, g_length_scale=0.7, g_signal_std=[0.5, 0.3], noise_std=0.05)
    gp = CompoundGP(**params).fit(_POOL[active], _U[active], _Y[active])
    for op in sequence:
        _apply(gp, active, op, compound=True)
    ref = CompoundGP(**params).fit(_POOL[active], _U[active], _Y[active])
    for x in _XQ[:3]:
        mean, cov = gp.posterior(x)
        mean_r, cov_r = ref.posterior(x)
        np.testing.assert_allclose(mean, mean_r, atol=1e-9)
        np.testing.assert_allclose(cov, cov_r, atol=1e-9)
