"""The filter's conic solver: a small dense interior-point method in C, as a CasADi external.

``min ½xᵀPx + qᵀx  s.t.  h − Gx ∈ ℝ₊^nl × Q^{q₁} × … ,  lb ≤ x ≤ ub`` — exactly the shape of every
QP/SOCP of the thesis (a few inputs, a few rows, a few cones).  An interior-point method is exact
for these programs where ``sqpmethod`` on a smoothed norm is not (apex optima, badly scaled cones,
``u_ref`` far outside the box), and being plain C (``cpp/conic/conic_ipm.c``: no allocation — the
caller's workspace —, bounded loops, re-entrant) it runs the same in the Python filter and inside a
C++ episode policy.  Barrier rows are unlimited: the per-row relaxation amounts are *separable*
variables, eliminated blockwise, so the Newton system is the inputs' dense block.

One *instance* per problem shape: :func:`conic_solver` writes a CasADi-convention wrapper with the
dimensions baked in, compiles it (cached) and returns it as ``ca.external``.  A CasADi graph that
calls the instance generates C that calls it by name; :func:`gpsafe._cc.casadi_library` appends
the instance's source to that C (:func:`gpsafe._cc.register_external_source`), so policies link it
without a library.
"""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path

import casadi as ca

from gpsafe import _cc

__all__ = ["IPM_LIMITS", "conic_solver", "ipm_core_source"]

# GPSAFE_IPM_DMAX in conic_ipm.h: the dense variables (inputs, CLF slacks); rows, cones and separable
# variables (one relaxation amount per barrier row) have no fixed limit
IPM_LIMITS = {"dense_variables": 64}
INFO_NAMES = ("status", "iterations", "primal_residual", "dual_residual", "gap")
_INSTANCES: dict[str, str] = {}  # external name -> its C source (core + wrapper)
_SOURCE_DIRS = ("gpsafe.control.program",)  # where the wheel installs cpp/conic (CMake install)


def _core_file(name: str) -> str:
    """``cpp/conic/<name>``: from the source tree when running from one (an editable install reads
    the file being edited), else as installed inside the package (the wheel: CMake installs it)."""
    repo = Path(__file__).resolve().parents[4] / "cpp" / "conic" / name
    if repo.is_file():
        return repo.read_text()
    res = resources.files(_SOURCE_DIRS[0]).joinpath(name)
    if res.is_file():
        return res.read_text()
    raise FileNotFoundError(
        f"the conic solver source {name} is neither in a source tree ({repo}) nor installed with gpsafe"
    )


def ipm_core_source() -> str:
    """The solver core (``cpp/conic/conic_ipm.c`` with its header inlined), shipped inside the package:
    one self-contained C text, appended to generated code."""
    header = _core_file("conic_ipm.h")
    core = _core_file("conic_ipm.c")
    include = '#include "conic_ipm.h"'
    if include not in core:
        raise RuntimeError("conic_ipm.c does not include conic_ipm.h")
    return core.replace(include, header, 1)


def _dense(n: int) -> str:
    return ", ".join(map(str, [n, 1, 0, n, *range(n)]))


def _wrapper(
    name: str,
    n: int,
    nl: int,
    cones: tuple[int, ...],
    srows: tuple[int, ...],
    max_iter: int,
    tol: float,
) -> str:
    mg = nl + sum(cones)
    ns = len(srows)
    nd = n - ns
    n_data = nd * nd + ns + n + mg * nd + ns + mg + 2 * n
    outs = [n, mg, n, n, len(INFO_NAMES)]
    qs = ", ".join(map(str, cones)) if cones else "0"
    ss = ", ".join(map(str, srows)) if srows else "0"
    sp_out = "\n".join(
        f"static const casadi_int {name}_sp_out{i}[] = {{{_dense(k)}}};" for i, k in enumerate(outs)
    )
    cases = "\n".join(f"    case {i}: return {name}_sp_out{i};" for i in range(len(outs)))
    offs = []
    o = 0
    for k in (nd * nd, ns, n, mg * nd, ns, mg, n, n):
        offs.append(o)
        o += k
    # own buffers after the core's workspace: x, z, zl, zu, info, and zero data for a NULL argument
    own = n + mg + n + n + 5 + n_data
    return f"""
#ifndef GPSAFE_IPM_INSTANCE_{name}
#define GPSAFE_IPM_INSTANCE_{name}
#ifndef casadi_real
#define casadi_real double
#endif
#define GPSAFE_EXPORT_{name} __attribute__((visibility("default")))
static const casadi_int {name}_sp_in0[] = {{{_dense(n_data)}}};
{sp_out}
static const int {name}_q[] = {{{qs}}};
static const int {name}_srow[] = {{{ss}}};
static void {name}_dims(gpsafe_ipm_dims* D) {{
  D->n = {n};
  D->ns = {ns};
  D->nl = {nl};
  D->nq = {len(cones)};
  D->q = {name}_q;
  D->srow = {name}_srow;
  D->max_iter = {int(max_iter)};
  D->tol = {float(tol)!r};
}}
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
  gpsafe_ipm_dims D;
  long long nw, niw;
  {name}_dims(&D);
  gpsafe_ipm_work(&D, &nw, &niw);
  if (sz_arg) *sz_arg = 1;
  if (sz_res) *sz_res = {len(outs)};
  if (sz_iw) *sz_iw = (casadi_int)niw;
  if (sz_w) *sz_w = (casadi_int)(nw + {own});
  return 0;
}}
GPSAFE_EXPORT_{name} int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  gpsafe_ipm_dims D;
  long long nw, niw;
  const double* d = arg[0];
  double *x, *z, *zl, *zu, *info;
  (void)mem;
  {name}_dims(&D);
  gpsafe_ipm_work(&D, &nw, &niw);
  x = w + nw;
  z = x + {n};
  zl = z + {mg};
  zu = zl + {n};
  info = zu + {n};
  if (!d) {{
    memset(info + 5, 0, sizeof(double) * {n_data});
    d = info + 5;
  }}
  gpsafe_ipm_solve(&D, d + {offs[0]}, d + {offs[1]}, d + {offs[2]}, d + {offs[3]}, d + {offs[4]}, d + {offs[5]}, d + {offs[6]}, d + {offs[7]}, x, z, zl, zu, info, w, (gpsafe_ipm_int*)iw);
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
    n: int,
    n_linear: int,
    cones: tuple[int, ...],
    *,
    separable_rows: tuple[int, ...] = (),
    max_iter: int = 50,
    tol: float = 1e-13,
) -> ca.Function:
    """A compiled solver instance ``data -> (x, z, zl, zu, info)`` for one problem shape.

    ``data = [vec(P_dd); ps; q; vec(G_d); gs; h; lb; ub]`` (matrices column-major): the last
    ``ns = len(separable_rows)`` variables are *separable* — a diagonal cost entry ``ps_j`` and a
    single entry ``gs_j`` of ``G`` at row ``separable_rows[j]`` (at most one per linear row or cone) —
    and ``P_dd``, ``G_d`` hold the dense variables' part (``ns = 0``: ``[vec(P); q; vec(G); h; lb;
    ub]``).  ``G`` has ``n_linear`` linear rows then the cones' rows.  ``info = [status, iterations,
    pres, dres, gap]`` (status 0 converged, 1 iteration limit, 2 infeasible, 3 numerical failure,
    4 invalid input).  The work per iteration is O(rows · (n − ns)²): any number of rows and
    separable variables, up to ``IPM_LIMITS["dense_variables"]`` dense ones."""
    cones = tuple(int(k) for k in cones)
    srows = tuple(int(r) for r in separable_rows)
    mg = n_linear + sum(cones)
    nd = n - len(srows)
    if not (isinstance(n, int) and n >= 1) or n_linear < 0:
        raise ValueError(f"the conic solver needs n >= 1 variables and n_linear >= 0, got {n}, {n_linear}")
    if not 0 <= nd <= IPM_LIMITS["dense_variables"]:
        raise ValueError(
            f"the conic solver takes at most {IPM_LIMITS['dense_variables']} dense variables "
            f"(inputs and shared slacks), got {nd} (n = {n}, separable {len(srows)})"
        )
    if min(cones, default=1) < 1:
        raise ValueError(f"every cone needs at least one row, got {cones}")
    if len(set(srows)) != len(srows) or any(not 0 <= r < mg for r in srows):
        raise ValueError(f"separable_rows must be distinct rows of G (0..{mg - 1}), got {srows}")
    o = n_linear
    for k in cones:
        if sum(o <= r < o + k for r in srows) > 1:
            raise ValueError(f"a cone (rows {o}..{o + k - 1}) may hold one separable variable, got {srows}")
        o += k
    key = hashlib.sha256(repr((n, n_linear, cones, srows, max_iter, tol)).encode()).hexdigest()[:12]
    name = f"gpsafe_ipm_{key}"
    if name not in _INSTANCES:
        # -O2 for the solver's loops even inside generated code compiled at -O1 or -O0 (gpsafe._cc,
        # _codegen.LARGE_SOURCE); -O3 ran a 200-row solve 7 % faster but took 2.5 s more to compile
        # per instance (3.2 -> 5.8 s, loaded), in every program
        _INSTANCES[name] = (
            '\n#pragma GCC optimize ("O2")\n'
            + ipm_core_source()
            + _wrapper(name, n, n_linear, cones, srows, max_iter, tol)
        )
        _cc.register_external_source(name, _INSTANCES[name])
    so = _cc.shared_library(_INSTANCES[name], stem=name)
    return ca.external(name, str(so))
