"""Scale-invariant correctness of the safety filter (issue 10), against the independent
scale-aware conic reference (:mod:`conic_reference`, Clarabel + KKT polish).

* the two examples of the issue, exactly: the m = 1 tiny-row QP (``u* = 0.0047211…``) and the
  robot apex SOCP (``u* ≈ [2.137e-4, −8.014e-4]``, feasible with a wide margin);
* a pinned input (``lb = ub``), also through the Ipopt backend whose opposite box multipliers
  swamped one global KKT scale;
* a quick sweep of every adversarial family (:mod:`filter_families`): ``optimal`` ⇒ relative
  violation ≤ 1e-6 and ``u`` within 1e-6·max(U) of ``u*`` (or the objective within 1e-8 of the cost
  scale); ``t* < −1e-6`` ⇒ not ``optimal``; ``t* ≥ 1e-6`` ⇒ ``optimal``.  The recovery rate is
  printed.  The full-size run is ``bench/bench_filter_accuracy.py``.
"""

from __future__ import annotations

import collections

import numpy as np
import pytest
from conic_reference import conic_reference, input_scale, relative_margins, relative_violation
from filter_families import FAMILIES, T_TOL, U_TOL, VIOL_TOL, apply, generate, instance, judge

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter

N_QUICK = 80  # per family (the benchmark runs ≥ 100,000)


def _check_optimal_and_accurate(f: SafetyFilter, expect_u: np.ndarray | None = None):
    P = f.problem()
    ref = conic_reference(P)
    assert ref.status == "optimal" and ref.polished
    assert ref.t_star >= T_TOL  # feasible with margin: the filter must say optimal
    if expect_u is not None:
        assert np.abs(ref.u - expect_u).max() <= 1e-9 * input_scale(P).max()  # the reference itself
    res = f.solve()
    assert res.status == "optimal", f"feasible program (t* = {ref.t_star:.3g}) reported {res.status}"
    assert relative_violation(P, np.concatenate([res.u, res.slack])) <= VIOL_TOL
    assert np.abs(res.u - ref.u).max() <= U_TOL * input_scale(P).max(), (res.u, ref.u)
    return res, ref


def test_issue_example_tiny_row_qp():
    """``a = 2.74e-12``, ``b = −5.80e-10``: the row is ``u ≤ −a/b = 0.0047211…``; an absolute
    −1e-9 test accepts ``u = u_ref = 0.356`` (violated by 14 % of the row's scale)."""
    lb, ub = -2.413739742205956, 2.0343005015426394
    a, b = 2.7403256743991577e-12, -5.804364556310699e-10
    f = SafetyFilter(1, [LinearConstraint("r")], (lb, ub), name="issue10_tiny")
    f.update({"u_ref": [0.3561566001582941], "r.a": a, "r.b": [b]})
    res, _ = _check_optimal_and_accurate(f, expect_u=np.array([-a / b]))
    assert res.u[0] == pytest.approx(0.0047211, abs=1e-7)


def test_issue_example_robot_apex_socp():
    """The Chapter-6 robot step near the cone apex: feasible with a wide margin, gpsafe returned
    ``solver-error`` after ~0.4 s."""
    f = SafetyFilter(2, [ConeConstraint("c", rows=2)], (-1.0, 1.0), name="issue10_robot")
    f.update(
        {
            "u_ref": [11.958523783225742, -5.762300468370725],
            "c.a": 0.011025904855196611,
            "c.b": [-17.080244717084547, 4.189348650570349],
            "c.M": np.diag([4.950617642125793, 4.838214247203178]),
            "c.c": [0.0, 0.0],
        }
    )
    res, ref = _check_optimal_and_accurate(f)
    assert ref.t_star > 0.1
    assert res.u == pytest.approx([2.137e-4, -8.014e-4], abs=2e-7)


@pytest.mark.parametrize("solver", ["ipm", "ipopt"])
def test_pinned_input_inactive_row(solver):
    """``lb_1 = ub_1``: opposite box multipliers of a pinned input must not hide an inactive row
    carrying a multiplier (the optimum is ``u = [0.4, 0.5]``, row ``r2`` active, ``r1`` inactive)."""
    f = SafetyFilter(
        2,
        [LinearConstraint("r1"), LinearConstraint("r2")],
        (-1.0, 1.0),
        solver=solver,
        name=f"issue10_pin_{solver}",
    )
    f.update(
        {
            "lb": [-1.0, 0.5],
            "ub": [1.0, 0.5],
            "u_ref": [0.8, -0.3],
            "r1.a": 1.0,
            "r1.b": [0.1, 0.2],
            "r2.a": 0.4,
            "r2.b": [-1.0, 0.0],
        }
    )
    _check_optimal_and_accurate(f, expect_u=np.array([0.4, 0.5]))


def test_pinned_input_random_ipopt():
    """Random pinned-input programs through the Ipopt backend (the issue's 1.7 %-off case)."""
    f = SafetyFilter(
        2,
        [LinearConstraint("r1"), LinearConstraint("r2")],
        (-1.0, 1.0),
        solver="ipopt",
        name="issue10_pin_rand",
    )
    rng = np.random.default_rng(7)
    bad = []
    for i in range(40):
        fixed = rng.uniform(-0.5, 0.5)
        uf = np.array([rng.uniform(-0.8, 0.8), fixed])
        vals = {"lb": [-1.0, fixed], "ub": [1.0, fixed], "u_ref": rng.uniform(-3, 3, 2)}
        for nm in ("r1", "r2"):
            b = 10.0 ** rng.uniform(-3, 3) * rng.normal(size=2)
            vals[f"{nm}.b"], vals[f"{nm}.a"] = (
                b,
                -b @ uf + (0 if rng.random() < 0.5 else abs(b[0]) * rng.exponential(0.3)),
            )
        f.update(vals)
        P = f.problem()
        ref = conic_reference(P)
        res = f.solve()
        err = np.abs(res.u - ref.u).max()
        if ref.t_star >= T_TOL and (res.status != "optimal" or err > U_TOL):
            bad.append((i, res.status, err))
    assert not bad, bad


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_sweep(family, capsys):
    verdicts = [judge(inst) for inst in generate(family, N_QUICK, seed=1)]
    counts = collections.Counter(k for v in verdicts for k in v.failures)
    rec = sum(v.recovered for v in verdicts) / len(verdicts)
    statuses = collections.Counter(v.status for v in verdicts)
    with capsys.disabled():
        print(
            f"\n[{family}] n={len(verdicts)} statuses={dict(statuses)} recovery rate={rec:.1%} failures={dict(counts)}"
        )
    assert sum(not v.polished for v in verdicts) <= 0.05 * len(verdicts)  # else Clarabel only (~1e-8)
    # the family is what it claims to be (a test that cannot pass on trivial instances)
    t = np.array([v.t_star for v in verdicts])
    if family == "infeasible":
        assert ((t >= -5.01e-2) & (t <= -0.99e-4)).all(), t
    else:
        assert (t >= T_TOL).mean() >= 0.5, "family must be mostly feasible with margin"
    worst = sorted((v for v in verdicts if v.failures), key=lambda v: -v.violation)[:5]
    assert not counts, f"{family}: {dict(counts)} of {len(verdicts)}; e.g. " + "; ".join(
        f"#{v.index} {v.status} t*={v.t_star:.2e} viol={v.violation:.2e} u_err={v.u_err:.2e} {v.failures}"
        for v in worst
    )


def test_families_are_deterministic_and_what_they_claim():
    """Same seed, same instance; and each family has the property it is named for (checked on
    the reference, so that the sweep cannot pass on trivial instances)."""
    a, b = instance("apex", 3, seed=2), instance("apex", 3, seed=2)
    assert a.structure == b.structure and all(np.array_equal(a.values[k], b.values[k]) for k in a.values)
    n = 40
    refs = {
        fam: [(inst, conic_reference(apply(inst).problem())) for inst in generate(fam, n, seed=9)]
        for fam in FAMILIES
    }
    apex = sum(any(x.startswith("apex") for x in r.active) for _, r in refs["apex"])
    assert apex >= 0.3 * n, apex  # optimum exactly at the apex
    for i, _r in refs["parallel"]:  # two rows at an angle 1e-10..1e-6, both tight at the optimum
        b1, b2 = i.values["r1.b"], i.values["r2.b"]
        cos = b1 @ b2 / np.linalg.norm(b1) / np.linalg.norm(b2)
        assert np.sqrt(max(0.0, 2 * (1 - cos))) <= 2e-6
    tight = sum(
        np.abs(relative_margins(apply(i).problem(), r.w)[:2]).max() <= 1e-9 for i, r in refs["parallel"]
    )
    assert tight >= 0.8 * n, tight
    assert all((i.values["lb"] == i.values["ub"]).any() for i, _ in refs["pinned"])
    far = [i for i, _ in refs["far_uref"] if "u_ref" in i.values]
    assert far and all(
        np.abs(i.values["u_ref"] - 0.5 * (i.values["lb"] + i.values["ub"])).max()
        >= 50 * np.max(i.values["ub"] - i.values["lb"])
        for i in far
    )
    scales = [abs(i.values["r1.a"]) + np.abs(i.values["r1.b"]).sum() for i, _ in refs["coef_range"]]
    assert max(scales) / min(scales) >= 1e12
    assert all(r.status == "infeasible" for _, r in refs["infeasible"])
