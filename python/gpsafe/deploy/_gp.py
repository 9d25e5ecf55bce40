"""A GP's joint posterior of its parts as plain C with its training data embedded.

The C++ core's :meth:`StructuredGP.parts_posterior` computes, at one state ``x``, the cross
covariances ``C[:, p] = w_p(X) .* k_p(X, x)``, the mean ``Cᵀ α`` and the covariance
``diag(σ_f²) − (L⁻¹C)ᵀ(L⁻¹C)`` (each variance floored at its rounding resolution).  Here the
same arithmetic is written out in C over constant arrays — the scaled training inputs, the
weights, ``α = K⁻¹y`` and the factor ``L`` read from the core (not refactored) — as a
CasADi-convention function ``x -> [mean (P); vec(cov) (P×P)]``, the layout of one GP's segment
of a policy's ``g`` input.  Like the conic solver it is registered as an external source, so a
CasADi graph that calls it generates C that contains it (no library, no Python, no allocation:
its scratch is the caller's work vector).

Sizes: the source holds ``N (d P + P + 1) + N (N + 1) / 2`` numbers for ``N`` points; up to
:data:`MAX_POINTS` (2,000: a ~2 M-entry factor, ~40 MB of C, ~16 MB of object code) is accepted.
"""

from __future__ import annotations

import hashlib
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import _cc, _core

__all__ = ["MAX_POINTS", "gp_posterior_function", "native_core"]

#: most training points a GP may have to be embedded (the factor grows as N²/2)
MAX_POINTS = 2000


def native_core(gp: Any) -> Any:
    """The C++ core of a GP model (``gp.native``), or a ``_core.StructuredGP`` itself."""
    if isinstance(gp, _core.StructuredGP):
        return gp
    core = getattr(type(gp), "native", None)
    return gp.native if core is not None else gp.__dict__["_core"]


def _array(values: np.ndarray) -> str:
    vals = np.asarray(values, dtype=float).reshape(-1)
    if not np.isfinite(vals).all():
        raise ValueError("the GP's data are not finite")
    if vals.size == 0:
        return "{0.0}"
    lines = [", ".join(repr(float(v)) for v in vals[i : i + 8]) for i in range(0, vals.size, 8)]
    return "{\n  " + ",\n  ".join(lines) + "}"


def gp_source(name: str, core: Any) -> str:
    """The C of ``name(x) -> g`` for one GP core (see the module doc)."""
    n_pts, d, P = int(core.size), int(core.dim), int(core.n_parts)
    if n_pts > MAX_POINTS:
        raise ValueError(
            f"the GP holds {n_pts} training points; at most {MAX_POINTS} are embedded in exported C "
            f"(its factor alone would be {n_pts * (n_pts + 1) // 2} numbers): subsample or budget it "
            "(set_budget) before exporting"
        )
    parts = core.parts
    ls = np.array([np.asarray(k.length_scales, dtype=float) for k in parts])  # P x d
    sf2 = np.array([k.signal_std**2 for k in parts])
    X = np.asarray(core.X, dtype=float).reshape(n_pts, d)
    xs = np.stack([X / ls[p] for p in range(P)]) if n_pts else np.zeros((P, 0, d))  # P x N x d
    W = np.asarray(core.W, dtype=float).reshape(n_pts, -1) if core.weighted else np.zeros((0, 0))
    alpha = np.asarray(core.alpha, dtype=float).reshape(-1)
    L = np.asarray(core.factor, dtype=float).reshape(n_pts, n_pts)
    packed = np.concatenate([L[i, : i + 1] for i in range(n_pts)]) if n_pts else np.zeros(0)
    G = P + P * P
    weighted = int(bool(core.weighted))
    eps = float(np.finfo(float).eps)
    return f"""
#ifndef GPSAFE_GP_{name}
#define GPSAFE_GP_{name}
#include <math.h>
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#define GPSAFE_EXPORT_{name} __attribute__((visibility("default")))
/* GP posterior of {P} part(s) on {n_pts} points of dimension {d} (gpsafe.deploy) */
static const double {name}_ls[] = {_array(ls)};
static const double {name}_sf2[] = {_array(sf2)};
static const double {name}_xs[] = {_array(xs)};
static const double {name}_w[] = {_array(W)};
static const double {name}_alpha[] = {_array(alpha)};
static const double {name}_L[] = {_array(packed)};
static const casadi_int {name}_sp_in0[] = {{{d}, 1, 0, {d}, {", ".join(map(str, range(d)))}}};
static const casadi_int {name}_sp_out0[] = {{{G}, 1, 0, {G}, {", ".join(map(str, range(G)))}}};
GPSAFE_EXPORT_{name} casadi_int {name}_n_in(void) {{ return 1; }}
GPSAFE_EXPORT_{name} casadi_int {name}_n_out(void) {{ return 1; }}
GPSAFE_EXPORT_{name} const casadi_int* {name}_sparsity_in(casadi_int i) {{ return i == 0 ? {name}_sp_in0 : 0; }}
GPSAFE_EXPORT_{name} const casadi_int* {name}_sparsity_out(casadi_int i) {{ return i == 0 ? {name}_sp_out0 : 0; }}
GPSAFE_EXPORT_{name} int {name}_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {{
  if (sz_arg) *sz_arg = 1;
  if (sz_res) *sz_res = 1;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = {max(n_pts * P, 1)};
  return 0;
}}
/* a . b over n entries, four partial sums (the loops the posterior spends its time in) */
static double {name}_dot(const double* a, const double* b, int n) {{
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  int i;
  for (i = 0; i + 3 < n; i += 4) {{
    s0 += a[i] * b[i];
    s1 += a[i + 1] * b[i + 1];
    s2 += a[i + 2] * b[i + 2];
    s3 += a[i + 3] * b[i + 3];
  }}
  for (; i < n; ++i) s0 += a[i] * b[i];
  return (s0 + s1) + (s2 + s3);
}}
/* g = [mean (P); vec(cov) (P x P, column-major)]; returns 1 for a non-finite state or result */
GPSAFE_EXPORT_{name} int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  const int N = {n_pts}, D = {d}, P = {P};
  const double* x = arg[0];
  double* g = res[0];
  double qs[{d}], mean[{P}], cov[{P * P}], acc, prior, q;
  int i, k, a, b, p, bad = 0;
  (void)iw;
  (void)mem;
  for (k = 0; k < D; ++k) bad |= !isfinite(x[k]);
  for (p = 0; p < P; ++p) {{
    mean[p] = 0.0;
    for (k = 0; k < D; ++k) qs[k] = x[k] / {name}_ls[p * D + k];
    for (i = 0; i < N; ++i) {{
      const double* xi = {name}_xs + ((long)p * N + i) * D;
      acc = 0.0;
      for (k = 0; k < D; ++k) acc += (xi[k] - qs[k]) * (xi[k] - qs[k]);
      w[i + (long)p * N] = {name}_sf2[p] * exp(-0.5 * acc);
      if ({weighted}) w[i + (long)p * N] *= {name}_w[(long)i * P + p];
      mean[p] += w[i + (long)p * N] * {name}_alpha[i];
    }}
  }}
  /* V = L^-1 C in place (forward substitution, L packed by rows; four partial sums per dot product) */
  for (p = 0; p < P; ++p) {{
    double* v = w + (long)p * N;
    long o = 0;
    for (i = 0; i < N; ++i) {{
      v[i] = (v[i] - {name}_dot({name}_L + o, v, i)) / {name}_L[o + i];
      o += i + 1;
    }}
  }}
  for (a = 0; a < P; ++a)
    for (b = 0; b < P; ++b)
      cov[a + b * P] = (a == b ? {name}_sf2[a] : 0.0) - {name}_dot(w + (long)a * N, w + (long)b * N, N);
  for (p = 0; p < P; ++p) {{ /* floor at the rounding resolution of prior - q (gpsafe::variance_resolution) */
    prior = {name}_sf2[p];
    q = prior - cov[p + p * P];
    acc = (N + 2) * {eps!r} * (fabs(prior) + fabs(q));
    if (N > 0 && cov[p + p * P] < acc) cov[p + p * P] = acc;
  }}
  for (p = 0; p < P; ++p) g[p] = mean[p];
  for (k = 0; k < P * P; ++k) g[P + k] = cov[k];
  for (k = 0; k < P + P * P; ++k) bad |= !isfinite(g[k]);
  return bad;
}}
#endif
"""


def gp_posterior_function(core: Any, stem: str = "gpsafe_gp") -> ca.Function:
    """``x -> g`` of one GP core as a compiled CasADi external whose C is appended to any
    generated code that calls it (named by a digest of its data: equal GPs share one)."""
    probe = gp_source("NAME", core)
    name = f"{stem}_{hashlib.sha256(probe.encode()).hexdigest()[:12]}"
    source = probe.replace("NAME", name)
    _cc.register_external_source(name, source)
    so = _cc.shared_library(source, stem=name)
    return ca.external(name, str(so))
