"""The filter's threading contract: one filter per thread; a concurrent solve is refused, never
answered with the other thread's numbers (issue 11: a shared filter returned the other thread's
answer, reported optimal)."""

import threading

import numpy as np
import pytest

from gpsafe.control import LinearConstraint, SafetyFilter


def test_concurrent_solve_is_refused_not_mixed():
    f = SafetyFilter(1, [LinearConstraint("r")], (-1, 1), name="threads")
    f.update({"u_ref": [0.3], "r.a": 0.5, "r.b": [1.0]})
    errors = []
    f._busy.acquire()  # another thread is inside solve()
    try:
        t = threading.Thread(target=lambda: errors.append(_try(f)))
        t.start()
        t.join(10)
    finally:
        f._busy.release()
    assert len(errors) == 1 and isinstance(errors[0], RuntimeError) and "another thread" in str(errors[0])
    assert f.solve().u == pytest.approx([0.3])  # usable again afterwards


def test_one_filter_per_thread_gives_each_its_own_answer():
    refs = {k: 0.1 * k - 0.4 for k in range(8)}
    out = {}

    def work(k):
        g = SafetyFilter(1, [LinearConstraint("r")], (-1, 1), name="threads_own")
        g.update({"u_ref": [refs[k]], "r.a": 1.0, "r.b": [0.0]})
        out[k] = [float(g.solve().u[0]) for _ in range(200)]

    threads = [threading.Thread(target=work, args=(k,)) for k in refs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for k, us in out.items():
        np.testing.assert_allclose(us, refs[k], rtol=0, atol=1e-12)
    assert len(out) == len(refs)


def _try(f):
    try:
        f.solve()
    except Exception as exc:
        return exc
    return None
