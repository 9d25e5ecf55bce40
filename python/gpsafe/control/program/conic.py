"""The filter's conic solver: a small dense interior-point method in C, as a CasADi external.

``min ½xᵀPx + qᵀx  s.t.  h − Gx ∈ ℝ₊^nl × Q^{q₁} × … ,  lb ≤ x ≤ ub`` — exactly the shape of every
QP/SOCP of the thesis (a few inputs, a few rows, a few cones).  An interior-point method is exact
for these programs where ``sqpmethod`` on a smoothed norm is not (apex optima, badly scaled cones,
``u_ref`` far outside the box), and being plain C (``conic_ipm.c``: no allocation, bounded loops,
re-entrant) it runs the same in the Python filter and inside a C++ episode policy.

One *instance* per problem shape: :func:`conic_solver` writes a CasADi-convention wrapper with the
dimensions baked in, compiles it (cached) and returns it as ``ca.external``.  A CasADi graph that
calls the instance generates C that calls it by name; :func:`gpsafe._cc.casadi_library` appends
the instance's source to that C (:func:`gpsafe._cc.register_external_source`), so policies link it
without a library.
"""

from __future__ import annotations

import hashlib
from importlib import resources

import casadi as ca

from gpsafe import _cc

__all__ = ["IPM_LIMITS", "conic_solver", "ipm_core_source"]

IPM_LIMITS = {"variables": 24, "rows": 96, "cones": 16}  # GPSAFE_IPM_NMAX / MMAX / QMAX in conic_ipm.c
INFO_NAMES = ("status", "iterations", "primal_residual", "dual_residual", "gap")
_INSTANCES: dict[str, str] = {}  # external name -> its C source (core + wrapper)


def ipm_core_source() -> str:
    """The solver core (``conic_ipm.c``), shipped inside the package."""
    return resources.files("gpsafe.control.program").joinpath("conic_ipm.c").read_text()


def _dense(n: int) -> str:
    return ", ".join(map(str, [n, 1, 0, n, *range(n)]))


def _wrapper(name: str, n: int, nl: int, cones: tuple[int, ...], max_iter: int, tol: float) -> str:
    mg = nl + sum(cones)
    n_data = n * n + n + mg * n + mg + 2 * n
    outs = [n, mg, n, n, len(INFO_NAMES)]
    qs = ", ".join(map(str, cones)) if cones else "0"
    sp_out = "\n".join(
        f"static const casadi_int {name}_sp_out{i}[] = {{{_dense(k)}}};" for i, k in enumerate(outs)
    )
    cases = "\n".join(f"    case {i}: return {name}_sp_out{i};" for i in range(len(outs)))
    offs = []
    o = 0
    for k in (n * n, n, mg * n, mg, n, n):
        offs.append(o)
        o += k
    return f"""
#ifndef GPSAFE_IPM_INSTANCE_{name}
#define GPSAFE_IPM_INSTANCE_{name}
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#define GPSAFE_EXPORT_{name} __attribute__((visibility("default")))
static const casadi_int {name}_sp_in0[] = {{{_dense(n_data)}}};
{sp_out}
GPSAFE_EXPORT_{name} casadi_int {name}_n_in(void) {{ return 1; }}
GPSAFE_EXPORT_{name} casadi_int {name}_n_out(void) {{ return {len(outs)}; }}
GPSAFE_EXPORT_{name} const casadi_int* {name}_sparsity_in(casadi_int i) {{ return i == 0 ? {name}_sp_in0 : 0; }}
GPSAFE_EXPORT_{name} const casadi_int* {name}_sparsity_out(casadi_int i) {{
  switch (i) {{
{cases}
    default: return 0;
  }}
}}
GPSAFE_EXPORT_{name} int {name}_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {{
  if (sz_arg) *sz_arg = 1;
  if (sz_res) *sz_res = {len(outs)};
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = 0;
  return 0;
}}
GPSAFE_EXPORT_{name} int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  static const int qd[] = {{{qs}}};
  gpsafe_ipm_dims D;
  double zero[{n_data}];
  double x[{n}], z[{max(mg, 1)}], zl[{n}], zu[{n}], info[5];
  const double* d = arg[0];
  (void)iw;
  (void)w;
  (void)mem;
  if (!d) {{
    memset(zero, 0, sizeof(zero));
    d = zero;
  }}
  D.n = {n};
  D.nl = {nl};
  D.nq = {len(cones)};
  for (int k = 0; k < D.nq; ++k) D.q[k] = qd[k];
  D.max_iter = {int(max_iter)};
  D.tol = {float(tol)!r};
  gpsafe_ipm_solve(&D, d + {offs[0]}, d + {offs[1]}, d + {offs[2]}, d + {offs[3]}, d + {offs[4]}, d + {offs[5]}, x, z, zl, zu, info);
  if (res[0]) memcpy(res[0], x, sizeof(double) * {n});
  if (res[1]) memcpy(res[1], z, sizeof(double) * {mg});
  if (res[2]) memcpy(res[2], zl, sizeof(double) * {n});
  if (res[3]) memcpy(res[3], zu, sizeof(double) * {n});
  if (res[4]) memcpy(res[4], info, sizeof(double) * 5);
  return 0;
}}
#endif
"""


def conic_solver(
    n: int, n_linear: int, cones: tuple[int, ...], *, max_iter: int = 50, tol: float = 1e-13
) -> ca.Function:
    """A compiled solver instance ``data -> (x, z, zl, zu, info)`` for one problem shape.

    ``data = [vec(P); q; vec(G); h; lb; ub]`` (matrices column-major); ``G`` has ``n_linear`` linear
    rows then the cones' rows.  ``info = [status, iterations, pres, dres, gap]`` (status 0 converged,
    1 iteration limit, 2 infeasible, 3 numerical failure, 4 invalid input)."""
    cones = tuple(int(k) for k in cones)
    mg = n_linear + sum(cones)
    if not 1 <= n <= IPM_LIMITS["variables"]:
        raise ValueError(f"the conic solver takes 1..{IPM_LIMITS['variables']} variables, got {n}")
    if mg + 2 * n > IPM_LIMITS["rows"] or len(cones) > IPM_LIMITS["cones"] or min(cones, default=1) < 1:
        raise ValueError(
            f"program too large for the dense conic solver: {mg} rows, cones {cones} (limits {IPM_LIMITS})"
        )
    key = hashlib.sha256(repr((n, n_linear, cones, max_iter, tol)).encode()).hexdigest()[:12]
    name = f"gpsafe_ipm_{key}"
    if name not in _INSTANCES:
        # -O2 for the solver's loops even inside generated code compiled at -O1 (gpsafe._cc)
        _INSTANCES[name] = (
            '\n#pragma GCC optimize ("O2")\n'
            + ipm_core_source()
            + _wrapper(name, n, n_linear, cones, max_iter, tol)
        )
        _cc.register_external_source(name, _INSTANCES[name])
    so = _cc.shared_library(_INSTANCES[name], stem=name)
    return ca.external(name, str(so))
