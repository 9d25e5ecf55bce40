/* gpsafe conic interior-point solver for the small programs of the safety filter.
 *
 *   minimise  1/2 x'Px + q'x   subject to   h - Gx in K,   lb <= x <= ub
 *
 * K = R+^nl x Q^{q_1} x ... x Q^{q_k} (second-order cones, first entry the "t" part).  Dense, no
 * allocation, every loop bounded: a primal-dual path-following method with Nesterov-Todd scaling and
 * Mehrotra's predictor-corrector (Vandenberghe, "The CVXOPT linear and quadratic cone program
 * solvers", 2010, sections 4-5).  Inputs pinned by their bounds (ub - lb tiny) are eliminated before
 * solving, so a pinned box never leaves the method without an interior; their multipliers are
 * recovered from stationarity.  The answer is NOT trusted by the caller: the filter verifies it.
 *
 * Status (info[0]): 0 converged, 1 iteration limit, 2 primal infeasible (certificate found),
 * 3 numerical failure (non-finite iterate, factorisation failed), 4 invalid input.
 * info = [status, iterations, primal residual, dual residual, duality gap].
 *
 * The same file is compiled into the filter library and into any C++ episode policy that embeds the
 * filter; the include guard lets several filters share one translation unit.
 */
#ifndef GPSAFE_CONIC_IPM_CORE
#define GPSAFE_CONIC_IPM_CORE
#include <math.h>
#include <string.h>

#define GPSAFE_IPM_NMAX 24 /* decision variables */
#define GPSAFE_IPM_MMAX 96 /* rows of G plus box rows */
#define GPSAFE_IPM_QMAX 16 /* second-order cones */

typedef struct {
  int n;                  /* variables */
  int nl;                 /* linear rows of G (the first nl rows) */
  int nq;                 /* number of second-order cones (after the linear rows) */
  int q[GPSAFE_IPM_QMAX]; /* their dimensions (>= 1) */
  int max_iter;           /* iteration limit */
  double tol;             /* relative stopping tolerance */
} gpsafe_ipm_dims;

/* ---------------------------------------------------------------- cone algebra on one block */
/* blocks: linear entries are blocks of size 1 with kind 0; SOCs kind 1 */
typedef struct {
  int nb;                       /* number of blocks */
  int off[GPSAFE_IPM_MMAX + 1]; /* offsets */
  int soc[GPSAFE_IPM_MMAX];     /* 1 for a second-order cone */
} gpsafe_ipm_blocks;

/* NT scaling of one block: W = beta (2 v v' - J) for SOCs (v stored in w), sqrt(s/z) for linear entries */
typedef struct {
  double beta[GPSAFE_IPM_MMAX];
  double w[GPSAFE_IPM_MMAX];  /* per entry: v (SOC) or the scaling sqrt(s/z) (linear) */
  double wi[GPSAFE_IPM_MMAX]; /* linear entries: 1 / w */
} gpsafe_ipm_scaling;

static double gpsafe_ipm_soc_det(const double* v, int k) {
  double s = 0.0;
  for (int i = 1; i < k; ++i) s += v[i] * v[i];
  s = sqrt(s);
  return (v[0] - s) * (v[0] + s); /* factored: no cancellation near the boundary */
}

/* smallest eigenvalue-like margin of v in the block: v_i (linear) or v0 - |v1| (SOC) */
static double gpsafe_ipm_min_margin(const gpsafe_ipm_blocks* B, const double* v) {
  double m = INFINITY;
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    double e;
    if (B->soc[b]) {
      double s = 0.0;
      for (int i = 1; i < k; ++i) s += v[o + i] * v[o + i];
      e = v[o] - sqrt(s);
    } else {
      e = v[o];
    }
    if (e < m) m = e;
  }
  return m;
}

static void gpsafe_ipm_add_e(const gpsafe_ipm_blocks* B, double* v, double t) {
  for (int b = 0; b < B->nb; ++b) v[B->off[b]] += t;
}

/* v := W v (inv = 0) or W^{-1} v (inv = 1), blockwise */
static void gpsafe_ipm_apply(const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S, double* v, int inv) {
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (!B->soc[b]) {
      v[o] *= inv ? S->wi[o] : S->w[o];
      continue;
    }
    const double* w = S->w + o;
    const double beta = S->beta[b];
    if (!inv) { /* beta (2 w (w'v) - J v) */
      double wv = 0.0;
      for (int i = 0; i < k; ++i) wv += w[i] * v[o + i];
      v[o] = beta * (2.0 * w[0] * wv - v[o]);
      for (int i = 1; i < k; ++i) v[o + i] = beta * (2.0 * w[i] * wv + v[o + i]);
    } else { /* (1/beta) (2 Jw (w'J v) - J v) */
      double wjv = w[0] * v[o];
      for (int i = 1; i < k; ++i) wjv -= w[i] * v[o + i];
      v[o] = (2.0 * w[0] * wjv - v[o]) / beta;
      for (int i = 1; i < k; ++i) v[o + i] = (-2.0 * w[i] * wjv + v[o + i]) / beta;
    }
  }
}

/* Jordan product r = u o v */
static void gpsafe_ipm_jprod(const gpsafe_ipm_blocks* B, const double* u, const double* v, double* r) {
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (!B->soc[b]) {
      r[o] = u[o] * v[o];
      continue;
    }
    double d = 0.0;
    for (int i = 0; i < k; ++i) d += u[o + i] * v[o + i];
    for (int i = 1; i < k; ++i) r[o + i] = u[o] * v[o + i] + v[o] * u[o + i];
    r[o] = d;
  }
}

/* r = lambda \ d: solves lambda o r = d (lambda in the interior) */
static void gpsafe_ipm_jdiv(const gpsafe_ipm_blocks* B, const double* lam, const double* d, double* r) {
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (!B->soc[b]) {
      r[o] = d[o] / lam[o];
      continue;
    }
    const double det = gpsafe_ipm_soc_det(lam + o, k);
    double l1d1 = 0.0;
    for (int i = 1; i < k; ++i) l1d1 += lam[o + i] * d[o + i];
    const double r0 = (lam[o] * d[o] - l1d1) / det;
    for (int i = 1; i < k; ++i) r[o + i] = (d[o + i] - r0 * lam[o + i]) / lam[o];
    r[o] = r0;
  }
}

/* largest alpha in [0, amax] with v + alpha d in the cone (v in the interior) */
static double gpsafe_ipm_step(const gpsafe_ipm_blocks* B, const double* v, const double* d, double amax) {
  double a = amax;
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (!B->soc[b]) {
      if (d[o] < 0.0) {
        const double t = -v[o] / d[o];
        if (t < a) a = t;
      }
      continue;
    }
    /* det(v + t d) = A t^2 + Bq t + C, C > 0: first positive root leaves the cone */
    double A = d[o] * d[o], Bq = v[o] * d[o], C = v[o] * v[o];
    for (int i = 1; i < k; ++i) {
      A -= d[o + i] * d[o + i];
      Bq -= v[o + i] * d[o + i];
      C -= v[o + i] * v[o + i];
    }
    Bq *= 2.0;
    double t = INFINITY;
    if (C <= 0.0) {
      t = 0.0;
    } else if (fabs(A) <= 1e-300) {
      if (Bq < 0.0) t = -C / Bq;
    } else {
      const double disc = Bq * Bq - 4.0 * A * C;
      if (disc >= 0.0) {
        const double sq = sqrt(disc);
        const double qq = -0.5 * (Bq + (Bq >= 0.0 ? sq : -sq));
        const double r1 = qq / A, r2 = (qq != 0.0) ? C / qq : INFINITY;
        if (r1 > 0.0 && r1 < t) t = r1;
        if (r2 > 0.0 && r2 < t) t = r2;
      }
    }
    /* the t-part must stay positive as well (the other nappe) */
    if (d[o] < 0.0) {
      const double t0 = -v[o] / d[o];
      if (t0 < t) t = t0;
    }
    if (t < a) a = t;
  }
  return a < 0.0 ? 0.0 : a;
}

/* NT scaling and lambda = W z; returns 0 on failure (not in the interior) */
static int gpsafe_ipm_nt(const gpsafe_ipm_blocks* B, const double* s, const double* z, gpsafe_ipm_scaling* S,
                         double* lam) {
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (!B->soc[b]) {
      if (!(s[o] > 0.0 && z[o] > 0.0)) return 0;
      S->w[o] = sqrt(s[o] / z[o]);
      S->wi[o] = 1.0 / S->w[o];
      lam[o] = z[o]; /* W z below: sqrt(s z) */
      continue;
    }
    const double ds = gpsafe_ipm_soc_det(s + o, k), dz = gpsafe_ipm_soc_det(z + o, k);
    if (!(ds > 0.0 && dz > 0.0 && s[o] > 0.0 && z[o] > 0.0)) return 0;
    const double ns = sqrt(ds), nz = sqrt(dz);
    double sz = 0.0;
    for (int i = 0; i < k; ++i) sz += s[o + i] * z[o + i];
    sz /= ns * nz;
    const double gamma = sqrt(0.5 * (1.0 + sz));
    S->beta[b] = sqrt(ns / nz);
    /* w-bar = (s/|s|_J + J z/|z|_J) / (2 gamma) is the NT point; W = beta (2 v v' - J) with
     * v = (w-bar + e) / sqrt(2 (w-bar_0 + 1)) (CVXOPT's representation, v'Jv = 1) */
    const double w0 = (s[o] / ns + z[o] / nz) / (2.0 * gamma);
    const double nv = sqrt(2.0 * (w0 + 1.0));
    S->w[o] = (w0 + 1.0) / nv;
    for (int i = 1; i < k; ++i) S->w[o + i] = (s[o + i] / ns - z[o + i] / nz) / (2.0 * gamma) / nv;
    for (int i = 0; i < k; ++i) lam[o + i] = z[o + i];
  }
  gpsafe_ipm_apply(B, S, lam, 0);
  return 1;
}

/* in-place Cholesky of the symmetric n x n matrix K (row-major, lower part used) after a symmetric
 * diagonal equilibration (K_ii -> 1: the curvatures of inputs and of a CLF slack can differ by 1e16);
 * the scaling is stored after the factor, so K needs n (n + 1) entries.  0 on failure. */
static int gpsafe_ipm_chol(double* K, int n) {
  double* dsc = K + n * n;
  for (int i = 0; i < n; ++i) {
    if (!(K[i * n + i] > 0.0) || !isfinite(K[i * n + i])) return 0;
    dsc[i] = 1.0 / sqrt(K[i * n + i]);
  }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j) K[i * n + j] *= dsc[i] * dsc[j];
  for (int j = 0; j < n; ++j) {
    double d = K[j * n + j];
    for (int k = 0; k < j; ++k) d -= K[j * n + k] * K[j * n + k];
    if (!(d > 0.0) || !isfinite(d)) return 0;
    d = sqrt(d);
    K[j * n + j] = d;
    for (int i = j + 1; i < n; ++i) {
      double v = K[i * n + j];
      for (int k = 0; k < j; ++k) v -= K[i * n + k] * K[j * n + k];
      K[i * n + j] = v / d;
    }
  }
  return 1;
}

static void gpsafe_ipm_cholsolve(const double* L, int n, double* x) {
  const double* dsc = L + n * n;
  for (int i = 0; i < n; ++i) x[i] *= dsc[i];
  for (int i = 0; i < n; ++i) {
    double v = x[i];
    for (int k = 0; k < i; ++k) v -= L[i * n + k] * x[k];
    x[i] = v / L[i * n + i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double v = x[i];
    for (int k = i + 1; k < n; ++k) v -= L[k * n + i] * x[k];
    x[i] = v / L[i * n + i];
  }
  for (int i = 0; i < n; ++i) x[i] *= dsc[i];
}

static double gpsafe_ipm_dot(const double* a, const double* b, int n) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}

static double gpsafe_ipm_amax(const double* a, int n) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) {
    const double v = fabs(a[i]);
    if (!(v <= s)) s = v; /* NaN propagates */
  }
  return s;
}

/* The reduced problem: free variables only, box rows appended to the linear rows. */
typedef struct {
  int n, m;                                    /* variables, rows */
  double P[GPSAFE_IPM_NMAX * GPSAFE_IPM_NMAX]; /* row-major n x n */
  double q[GPSAFE_IPM_NMAX];
  double G[GPSAFE_IPM_MMAX * GPSAFE_IPM_NMAX]; /* row-major m x n */
  double h[GPSAFE_IPM_MMAX];
} gpsafe_ipm_problem;

/* [P G'; G -W^2] [dx; dz] = [b1; b2] with the factor L of P + Gt'Gt, Gt = W^{-1} G (row-major m x n):
 * dx = L^{-T}L^{-1} (b1 + Gt' W^{-1} b2), dz = W^{-1} (Gt dx - W^{-1} b2) */
static void gpsafe_ipm_kkt_solve(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S,
                                 const double* L, const double* Gt, const double* b1, const double* b2, double* dx,
                                 double* dz) {
  const int n = R->n, m = R->m;
  double wb[GPSAFE_IPM_MMAX];
  memcpy(wb, b2, sizeof(double) * (size_t)m);
  gpsafe_ipm_apply(B, S, wb, 1);
  for (int j = 0; j < n; ++j) {
    double v = b1[j];
    for (int i = 0; i < m; ++i) v += Gt[i * n + j] * wb[i];
    dx[j] = v;
  }
  gpsafe_ipm_cholsolve(L, n, dx);
  for (int i = 0; i < m; ++i) {
    double v = -wb[i];
    for (int j = 0; j < n; ++j) v += Gt[i * n + j] * dx[j];
    dz[i] = v;
  }
  gpsafe_ipm_apply(B, S, dz, 1);
}

/* direction for the residuals (rx, rz) and the complementarity target d: dx, dz, ds.  Iterative
 * refinement on the unreduced system (up to 3 steps, only while digits are lost) keeps both residual
 * equations exact when W is badly conditioned near the solution; ds then comes from the primal
 * equation G dx + ds = -rz. */
static void gpsafe_ipm_direction(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S,
                                 const double* L, const double* Gt, const double* lam, const double* rx,
                                 const double* rz, const double* dtarget, int refine, double* dx, double* dz,
                                 double* ds) {
  const int n = R->n, m = R->m;
  double t[GPSAFE_IPM_MMAX], b1[GPSAFE_IPM_NMAX], b2[GPSAFE_IPM_MMAX];
  double e1[GPSAFE_IPM_NMAX], e2[GPSAFE_IPM_MMAX], cx[GPSAFE_IPM_NMAX], cz[GPSAFE_IPM_MMAX];
  gpsafe_ipm_jdiv(B, lam, dtarget, t); /* t = lambda \ d */
  memcpy(b2, t, sizeof(double) * (size_t)m);
  gpsafe_ipm_apply(B, S, b2, 0); /* W t */
  for (int i = 0; i < m; ++i) b2[i] = -rz[i] - b2[i];
  for (int j = 0; j < n; ++j) b1[j] = -rx[j];
  gpsafe_ipm_kkt_solve(R, B, S, L, Gt, b1, b2, dx, dz);
  const double bscale = fmax(gpsafe_ipm_amax(b1, n), gpsafe_ipm_amax(b2, m));
  for (int ref = 0; ref < refine; ++ref) {
    for (int j = 0; j < n; ++j) {
      double v = b1[j];
      for (int k = 0; k < n; ++k) v -= R->P[j * n + k] * dx[k];
      for (int i = 0; i < m; ++i) v -= R->G[i * n + j] * dz[i];
      e1[j] = v;
    }
    memcpy(e2, dz, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, S, e2, 0);
    gpsafe_ipm_apply(B, S, e2, 0); /* W^2 dz */
    for (int i = 0; i < m; ++i) {
      double v = b2[i] + e2[i];
      for (int j = 0; j < n; ++j) v -= R->G[i * n + j] * dx[j];
      e2[i] = v;
    }
    /* refine only when the solve lost digits (badly conditioned W near the solution) */
    if (fmax(gpsafe_ipm_amax(e1, n), gpsafe_ipm_amax(e2, m)) <= 1e-13 * bscale) break;
    gpsafe_ipm_kkt_solve(R, B, S, L, Gt, e1, e2, cx, cz);
    for (int j = 0; j < n; ++j) dx[j] += cx[j];
    for (int i = 0; i < m; ++i) dz[i] += cz[i];
  }
  for (int i = 0; i < m; ++i) {
    double v = -rz[i];
    for (int j = 0; j < n; ++j) v -= R->G[i * n + j] * dx[j];
    ds[i] = v;
  }
}

/* The core method on the reduced problem. x (n), s, z (m) out; returns the status. */
static int gpsafe_ipm_core(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, int max_iter, double tol, double* x,
                           double* s, double* z, double* info) {
  const int n = R->n, m = R->m;
  double K[GPSAFE_IPM_NMAX * (GPSAFE_IPM_NMAX + 1)], Gt[GPSAFE_IPM_MMAX * GPSAFE_IPM_NMAX];
  double rx[GPSAFE_IPM_NMAX], rz[GPSAFE_IPM_MMAX], lam[GPSAFE_IPM_MMAX], d[GPSAFE_IPM_MMAX];
  double dxa[GPSAFE_IPM_NMAX], dza[GPSAFE_IPM_MMAX], dsa[GPSAFE_IPM_MMAX];
  double dx[GPSAFE_IPM_NMAX], dzc[GPSAFE_IPM_MMAX], dsc[GPSAFE_IPM_MMAX];
  double u1[GPSAFE_IPM_MMAX], u2[GPSAFE_IPM_MMAX];
  gpsafe_ipm_scaling S;
  const double hn = fmax(1.0, gpsafe_ipm_amax(R->h, m));
  int nu = B->nb; /* degree of the cone */
  info[1] = 0.0;
  /* start: x = argmin 1/2 x'Px + q'x + 1/2 |Gx - h|^2; s = h - Gx, z = -s, both shifted inside */
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      double v = R->P[i * n + j];
      for (int k = 0; k < m; ++k) v += R->G[k * n + i] * R->G[k * n + j];
      K[i * n + j] = v;
    }
    double v = -R->q[i];
    for (int k = 0; k < m; ++k) v += R->G[k * n + i] * R->h[k];
    x[i] = v;
  }
  if (n > 0) {
    if (!gpsafe_ipm_chol(K, n)) return 3;
    gpsafe_ipm_cholsolve(K, n, x);
  }
  for (int k = 0; k < m; ++k) {
    double v = R->h[k];
    for (int j = 0; j < n; ++j) v -= R->G[k * n + j] * x[j];
    s[k] = v;
    z[k] = -v;
  }
  {
    const double ts = -gpsafe_ipm_min_margin(B, s), tz = -gpsafe_ipm_min_margin(B, z);
    const double ns = fmax(1.0, gpsafe_ipm_amax(s, m)), nz = fmax(1.0, gpsafe_ipm_amax(z, m));
    if (ts >= -1e-8 * ns) gpsafe_ipm_add_e(B, s, 1.0 + ts);
    if (tz >= -1e-8 * nz) gpsafe_ipm_add_e(B, z, 1.0 + tz);
  }
  int status = 1;
  for (int it = 0; it <= max_iter; ++it) {
    /* residuals */
    double dres = 0.0; /* per component, relative to the size of its terms (at least 1) */
    for (int j = 0; j < n; ++j) {
      double v = R->q[j], den = fabs(R->q[j]);
      for (int k = 0; k < n; ++k) {
        v += R->P[j * n + k] * x[k];
        den += fabs(R->P[j * n + k] * x[k]);
      }
      for (int i = 0; i < m; ++i) {
        v += R->G[i * n + j] * z[i];
        den += fabs(R->G[i * n + j] * z[i]);
      }
      rx[j] = v;
      dres = fmax(dres, fabs(v) / fmax(1.0, den));
    }
    for (int i = 0; i < m; ++i) {
      double v = s[i] - R->h[i];
      for (int j = 0; j < n; ++j) v += R->G[i * n + j] * x[j];
      rz[i] = v;
    }
    const double gap = gpsafe_ipm_dot(s, z, m);
    double pcost = gpsafe_ipm_dot(R->q, x, n);
    for (int i = 0; i < n; ++i) pcost += 0.5 * x[i] * gpsafe_ipm_dot(R->P + i * n, x, n);
    const double pres = gpsafe_ipm_amax(rz, m) / hn;
    info[1] = it;
    info[2] = pres;
    info[3] = dres;
    info[4] = gap;
    if (!(isfinite(pres) && isfinite(dres) && isfinite(gap) && isfinite(pcost))) return 3;
    /* complementarity as the Jordan product s o z (its vector part aligns z with s on an active
     * cone; the gap s'z alone tolerates a misalignment of order sqrt(gap)) */
    gpsafe_ipm_jprod(B, s, z, d);
    double comp = 0.0; /* per block, relative to the multiplier's size (at least 1) */
    for (int b = 0; b < B->nb; ++b) {
      const int o = B->off[b], k = B->off[b + 1] - o;
      comp = fmax(comp, gpsafe_ipm_amax(d + o, k) / fmax(1.0, gpsafe_ipm_amax(z + o, k)));
    }
    if (pres <= tol && dres <= tol && gap <= tol * fmax(1.0, fabs(pcost)) && comp <= tol) {
      status = 0;
      break;
    }
    /* primal infeasibility certificate: z in K*, G'z ~ 0, h'z < 0 */
    {
      const double hz = gpsafe_ipm_dot(R->h, z, m);
      if (hz < 0.0) {
        double gz = 0.0;
        for (int j = 0; j < n; ++j) {
          double v = 0.0;
          for (int i = 0; i < m; ++i) v += R->G[i * n + j] * z[i];
          if (fabs(v) > gz) gz = fabs(v);
        }
        if (gz <= 1e-10 * (-hz)) {
          status = 2;
          break;
        }
      }
    }
    if (it == max_iter) break;
    if (!gpsafe_ipm_nt(B, s, z, &S, lam)) return 3;
    /* K = P + Gt'Gt with Gt = W^{-1} G (column by column) */
    for (int j = 0; j < n; ++j) {
      double col[GPSAFE_IPM_MMAX];
      for (int i = 0; i < m; ++i) col[i] = R->G[i * n + j];
      gpsafe_ipm_apply(B, &S, col, 1);
      for (int i = 0; i < m; ++i) Gt[i * n + j] = col[i];
    }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j <= i; ++j) {
        double v = R->P[i * n + j];
        for (int k = 0; k < m; ++k) v += Gt[k * n + i] * Gt[k * n + j];
        K[i * n + j] = v;
        K[j * n + i] = v;
      }
    if (n > 0 && !gpsafe_ipm_chol(K, n)) return 3;
    /* predictor: d = -lambda o lambda */
    gpsafe_ipm_jprod(B, lam, lam, d);
    for (int i = 0; i < m; ++i) d[i] = -d[i];
    /* the scaling is badly conditioned only near the end: refine the Newton systems there */
    const int refine = gap / nu < 1e-5 ? 3 : 0;
    gpsafe_ipm_direction(R, B, &S, K, Gt, lam, rx, rz, d, refine, dxa, dza, dsa);
    const double aa = fmin(gpsafe_ipm_step(B, s, dsa, 1.0), gpsafe_ipm_step(B, z, dza, 1.0));
    const double mu = gap / nu;
    double sigma = 1.0 - aa;
    sigma = sigma * sigma * sigma;
    if (sigma < 0.0) sigma = 0.0;
    if (sigma > 1.0) sigma = 1.0;
    /* corrector: d = sigma mu e - lambda o lambda - (W^{-1} ds_a) o (W dz_a) */
    memcpy(u1, dsa, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, &S, u1, 1);
    memcpy(u2, dza, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, &S, u2, 0);
    gpsafe_ipm_jprod(B, u1, u2, dsc);
    gpsafe_ipm_jprod(B, lam, lam, d);
    for (int i = 0; i < m; ++i) d[i] = -d[i] - dsc[i];
    gpsafe_ipm_add_e(B, d, sigma * mu);
    gpsafe_ipm_direction(R, B, &S, K, Gt, lam, rx, rz, d, refine, dx, dzc, dsc);
    double a = fmin(gpsafe_ipm_step(B, s, dsc, INFINITY), gpsafe_ipm_step(B, z, dzc, INFINITY));
    a = fmin(1.0, 0.99 * a);
    if (!(a > 0.0)) return 3;
    for (int j = 0; j < n; ++j) x[j] += a * dx[j];
    for (int i = 0; i < m; ++i) {
      s[i] += a * dsc[i];
      z[i] += a * dzc[i];
    }
  }
  return status;
}

/* ---------------------------------------------------------------- polishing
 * An interior-point answer aligns the multiplier of an active cone with its slack only to about
 * sqrt(gap) (u off by ~1e-7 relative).  Polishing guesses the active set from the answer
 * (row: z > s; cone: inactive, active on its boundary (t = |v| > 0), or active at its apex
 * (s = 0)) and solves the equality KKT conditions of that set by Newton's method (3 steps).  The
 * polished point replaces the answer only if it is consistent (inactive blocks still feasible,
 * multipliers in the dual cone) and its KKT residual is smaller. */
#define GPSAFE_IPM_PMAX 40 /* largest polishing system */

/* solve A y = b (dense, row-major k x k) by Gaussian elimination with partial pivoting, after
 * equilibrating rows and columns (the KKT blocks differ by many orders: a CLF slack's curvature) */
static int gpsafe_ipm_lu_solve(double* A, double* b, int k) {
  double cs[GPSAFE_IPM_PMAX];
  for (int r = 0; r < k; ++r) {
    double mx = 0.0;
    for (int j = 0; j < k; ++j) mx = fmax(mx, fabs(A[r * k + j]));
    if (!(mx > 0.0) || !isfinite(mx)) return 0;
    for (int j = 0; j < k; ++j) A[r * k + j] /= mx;
    b[r] /= mx;
  }
  for (int j = 0; j < k; ++j) {
    double mx = 0.0;
    for (int r = 0; r < k; ++r) mx = fmax(mx, fabs(A[r * k + j]));
    if (!(mx > 0.0)) return 0;
    cs[j] = mx;
    for (int r = 0; r < k; ++r) A[r * k + j] /= mx;
  }
  for (int c = 0; c < k; ++c) {
    int piv = c;
    for (int r = c + 1; r < k; ++r)
      if (fabs(A[r * k + c]) > fabs(A[piv * k + c])) piv = r;
    if (!(fabs(A[piv * k + c]) > 1e-12)) return 0; /* (near) singular: a degenerate active set */
    if (piv != c) {
      for (int j = 0; j < k; ++j) {
        const double t = A[c * k + j];
        A[c * k + j] = A[piv * k + j];
        A[piv * k + j] = t;
      }
      const double t = b[c];
      b[c] = b[piv];
      b[piv] = t;
    }
    for (int r = c + 1; r < k; ++r) {
      const double f = A[r * k + c] / A[c * k + c];
      if (f == 0.0) continue;
      for (int j = c; j < k; ++j) A[r * k + j] -= f * A[c * k + j];
      b[r] -= f * b[c];
    }
  }
  for (int r = k - 1; r >= 0; --r) {
    double v = b[r];
    for (int j = r + 1; j < k; ++j) v -= A[r * k + j] * b[j];
    b[r] = v / A[r * k + r];
  }
  for (int j = 0; j < k; ++j) b[j] /= cs[j];
  return 1;
}

/* KKT residual of (x, z) for the active-set guess: stationarity, and the equalities of the set */
typedef struct {
  int kind[GPSAFE_IPM_MMAX]; /* per block: 0 inactive, 1 active row / boundary cone, 2 apex cone */
  int nb;
} gpsafe_ipm_set;

static double gpsafe_ipm_kkt_norm(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const double* x,
                                  const double* z) {
  const int n = R->n, m = R->m;
  double s[GPSAFE_IPM_MMAX], r = 0.0;
  for (int i = 0; i < m; ++i) {
    double v = R->h[i];
    for (int j = 0; j < n; ++j) v -= R->G[i * n + j] * x[j];
    s[i] = v;
  }
  for (int j = 0; j < n; ++j) {
    double v = R->q[j], den = fabs(R->q[j]);
    for (int k = 0; k < n; ++k) {
      v += R->P[j * n + k] * x[k];
      den += fabs(R->P[j * n + k] * x[k]);
    }
    for (int i = 0; i < m; ++i) {
      v += R->G[i * n + j] * z[i];
      den += fabs(R->G[i * n + j] * z[i]);
    }
    r = fmax(r, fabs(v) / fmax(1.0, den));
  }
  double jz[GPSAFE_IPM_MMAX];
  gpsafe_ipm_jprod(B, s, z, jz);
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    double zm = 0.0, c = 0.0;
    for (int i = 0; i < k; ++i) {
      zm = fmax(zm, fabs(z[o + i]));
      c = fmax(c, fabs(jz[o + i]));
    }
    r = fmax(r, c / fmax(1.0, zm));
  }
  const double viol = -gpsafe_ipm_min_margin(B, s);
  return fmax(r, viol);
}

static void gpsafe_ipm_polish(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, double* x, double* s,
                              double* z) {
  const int n = R->n, m = R->m;
  gpsafe_ipm_set A;
  int nvar = n, idx[GPSAFE_IPM_MMAX + 1];
  A.nb = B->nb;
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    idx[b] = nvar;
    if (!B->soc[b]) {
      A.kind[b] = z[o] > s[o] ? 1 : 0;
      nvar += A.kind[b];
      continue;
    }
    double ns = 0.0, nz = 0.0;
    for (int i = 1; i < k; ++i) {
      ns += s[o + i] * s[o + i];
      nz += z[o + i] * z[o + i];
    }
    ns = sqrt(ns);
    nz = sqrt(nz);
    if (s[o] - ns >= z[o]) {
      A.kind[b] = 0; /* slack margin dominates the multiplier: inactive */
    } else if (s[o] <= z[o] - nz || k == 1) {
      A.kind[b] = 2; /* slack smaller than the multiplier's interiority: apex */
      nvar += k;
    } else {
      A.kind[b] = 1; /* boundary */
      nvar += 1;
    }
  }
  if (nvar > GPSAFE_IPM_PMAX || nvar == n) return;
  double y[GPSAFE_IPM_PMAX], J[GPSAFE_IPM_PMAX * GPSAFE_IPM_PMAX], F[GPSAFE_IPM_PMAX];
  double zn[GPSAFE_IPM_MMAX];
  for (int j = 0; j < n; ++j) y[j] = x[j];
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o;
    if (A.kind[b] == 1) y[idx[b]] = z[o];
    if (A.kind[b] == 2)
      for (int i = 0; i < k; ++i) y[idx[b] + i] = z[o + i];
  }
  for (int it = 0; it < 3; ++it) {
    double sv[GPSAFE_IPM_MMAX];
    for (int i = 0; i < m; ++i) {
      double v = R->h[i];
      for (int j = 0; j < n; ++j) v -= R->G[i * n + j] * y[j];
      sv[i] = v;
    }
    memset(J, 0, sizeof(double) * (size_t)(nvar * nvar));
    for (int j = 0; j < n; ++j) {
      double v = R->q[j];
      for (int k = 0; k < n; ++k) {
        v += R->P[j * n + k] * y[k];
        J[j * nvar + k] = R->P[j * n + k];
      }
      F[j] = v;
    }
    for (int b = 0; b < B->nb; ++b) {
      const int o = B->off[b], k = B->off[b + 1] - o, c = idx[b];
      if (A.kind[b] == 0) continue;
      if (!B->soc[b] || A.kind[b] == 2) { /* equalities s = 0 with free multipliers */
        for (int i = 0; i < k; ++i) {
          const double lam = y[c + i];
          for (int j = 0; j < n; ++j) {
            F[j] += R->G[(o + i) * n + j] * lam;
            J[j * nvar + c + i] = R->G[(o + i) * n + j];
            J[(c + i) * nvar + j] = -R->G[(o + i) * n + j];
          }
          F[c + i] = sv[o + i];
        }
        continue;
      }
      /* boundary cone: t - |v| = 0, multiplier nu, z = nu (1, -v/|v|) */
      double nv = 0.0;
      for (int i = 1; i < k; ++i) nv += sv[o + i] * sv[o + i];
      nv = sqrt(nv);
      if (!(nv > 0.0)) return;
      const double nu = y[c];
      double grad[GPSAFE_IPM_NMAX]; /* d(t - |v|)/dx = -G_t + vhat' G_v */
      for (int j = 0; j < n; ++j) {
        double v = -R->G[o * n + j];
        for (int i = 1; i < k; ++i) v += sv[o + i] / nv * R->G[(o + i) * n + j];
        grad[j] = v;
      }
      for (int j = 0; j < n; ++j) {
        F[j] -= nu * grad[j];
        J[j * nvar + c] = -grad[j];
        J[c * nvar + j] = grad[j];
      }
      F[c] = sv[o] - nv;
      /* curvature: nu G_v' (I - vhat vhat') G_v / |v| */
      for (int j = 0; j < n; ++j)
        for (int l = 0; l < n; ++l) {
          double gg = 0.0, gv = 0.0, lv = 0.0;
          for (int i = 1; i < k; ++i) {
            gg += R->G[(o + i) * n + j] * R->G[(o + i) * n + l];
            gv += R->G[(o + i) * n + j] * sv[o + i];
            lv += R->G[(o + i) * n + l] * sv[o + i];
          }
          J[j * nvar + l] += nu * (gg - gv * lv / (nv * nv)) / nv;
        }
    }
    for (int i = 0; i < nvar; ++i) F[i] = -F[i];
    if (!gpsafe_ipm_lu_solve(J, F, nvar)) return;
    for (int i = 0; i < nvar; ++i) y[i] += F[i];
  }
  /* the polished multipliers in the conic convention, then accept only if consistent and better */
  double sv[GPSAFE_IPM_MMAX];
  for (int i = 0; i < m; ++i) {
    double v = R->h[i];
    for (int j = 0; j < n; ++j) v -= R->G[i * n + j] * y[j];
    sv[i] = v;
  }
  for (int b = 0; b < B->nb; ++b) {
    const int o = B->off[b], k = B->off[b + 1] - o, c = idx[b];
    if (A.kind[b] == 0) {
      for (int i = 0; i < k; ++i) zn[o + i] = 0.0;
    } else if (!B->soc[b] || A.kind[b] == 2) {
      for (int i = 0; i < k; ++i) zn[o + i] = y[c + i];
    } else {
      double nv = 0.0;
      for (int i = 1; i < k; ++i) nv += sv[o + i] * sv[o + i];
      nv = sqrt(nv);
      if (!(nv > 0.0)) return;
      zn[o] = y[c];
      for (int i = 1; i < k; ++i) zn[o + i] = -y[c] * sv[o + i] / nv;
    }
  }
  /* dual feasibility (the Newton step knows no signs) */
  const double zscale = fmax(1.0, gpsafe_ipm_amax(zn, m));
  if (gpsafe_ipm_min_margin(B, zn) < -1e-12 * zscale) return;
  const double before = gpsafe_ipm_kkt_norm(R, B, x, z), after = gpsafe_ipm_kkt_norm(R, B, y, zn);
  if (!(after < before)) return;
  for (int j = 0; j < n; ++j) x[j] = y[j];
  for (int i = 0; i < m; ++i) {
    s[i] = sv[i];
    z[i] = zn[i];
  }
}

/* Full interface: P (n x n, column-major), q (n), G (mG x n, column-major, mG = nl + sum q), h (mG),
 * lb, ub (n; +-inf allowed).  Out: x (n), z (mG), zl, zu (n), info (5). */
static int gpsafe_ipm_solve(const gpsafe_ipm_dims* D, const double* P, const double* q, const double* G,
                            const double* h, const double* lb, const double* ub, double* x, double* z, double* zl,
                            double* zu, double* info) {
  static const double nan_ = NAN;
  const int n = D->n;
  int mG = D->nl;
  for (int k = 0; k < D->nq; ++k) mG += D->q[k];
  for (int i = 0; i < 5; ++i) info[i] = nan_;
  for (int i = 0; i < n; ++i) x[i] = zl[i] = zu[i] = nan_;
  for (int i = 0; i < mG; ++i) z[i] = nan_;
  info[0] = 4;
  if (n < 1 || n > GPSAFE_IPM_NMAX || D->nl < 0 || D->nq < 0 || D->nq > GPSAFE_IPM_QMAX) return 4;
  for (int k = 0; k < D->nq; ++k)
    if (D->q[k] < 1) return 4;
  if (mG + 2 * n > GPSAFE_IPM_MMAX) return 4;
  /* finite data, consistent box */
  for (int i = 0; i < n * n; ++i)
    if (!isfinite(P[i])) return 4;
  for (int i = 0; i < n; ++i)
    if (!isfinite(q[i]) || isnan(lb[i]) || isnan(ub[i]) || lb[i] > ub[i] || lb[i] == INFINITY || ub[i] == -INFINITY)
      return 4;
  for (int i = 0; i < mG * n; ++i)
    if (!isfinite(G[i])) return 4;
  for (int i = 0; i < mG; ++i)
    if (!isfinite(h[i])) return 4;

  /* pinned inputs are eliminated */
  int freeidx[GPSAFE_IPM_NMAX], nf = 0;
  double xf[GPSAFE_IPM_NMAX];
  for (int i = 0; i < n; ++i) {
    const int fin = isfinite(lb[i]) && isfinite(ub[i]);
    if (fin && ub[i] - lb[i] <= 1e-12 * fmax(1.0, fmax(fabs(lb[i]), fabs(ub[i])))) {
      xf[i] = 0.5 * (lb[i] + ub[i]);
    } else {
      xf[i] = 0.0;
      freeidx[nf++] = i;
    }
  }
  gpsafe_ipm_problem R_local; /* on the stack: re-entrant */
  gpsafe_ipm_problem* R = &R_local;
  gpsafe_ipm_blocks B;
  R->n = nf;
  for (int a = 0; a < nf; ++a) {
    const int i = freeidx[a];
    double v = q[i];
    for (int j = 0; j < n; ++j) v += P[i + j * n] * xf[j]; /* fixed part (xf = 0 on free entries) */
    R->q[a] = v;
    for (int b = 0; b < nf; ++b) R->P[a * nf + b] = 0.5 * (P[i + freeidx[b] * n] + P[freeidx[b] + i * n]);
  }
  /* rows: linear rows of G, then the box rows of free variables, then the cones */
  int m = 0;
  int nlin = 0;
  for (int k = 0; k < D->nl; ++k, ++m) {
    double v = h[k];
    for (int j = 0; j < n; ++j) v -= G[k + j * mG] * xf[j];
    R->h[m] = v;
    for (int a = 0; a < nf; ++a) R->G[m * nf + a] = G[k + freeidx[a] * mG];
  }
  for (int a = 0; a < nf; ++a) {
    const int i = freeidx[a];
    if (isfinite(lb[i])) { /* x - lb >= 0: h = -lb, G = -e_i */
      for (int b = 0; b < nf; ++b) R->G[m * nf + b] = 0.0;
      R->G[m * nf + a] = -1.0;
      R->h[m++] = -lb[i];
    }
    if (isfinite(ub[i])) {
      for (int b = 0; b < nf; ++b) R->G[m * nf + b] = 0.0;
      R->G[m * nf + a] = 1.0;
      R->h[m++] = ub[i];
    }
  }
  nlin = m;
  for (int k = D->nl; k < mG; ++k, ++m) {
    double v = h[k];
    for (int j = 0; j < n; ++j) v -= G[k + j * mG] * xf[j];
    R->h[m] = v;
    for (int a = 0; a < nf; ++a) R->G[m * nf + a] = G[k + freeidx[a] * mG];
  }
  R->m = m;
  B.nb = 0;
  for (int i = 0; i < nlin; ++i) {
    B.off[B.nb] = i;
    B.soc[B.nb++] = 0;
  }
  {
    int o = nlin;
    for (int k = 0; k < D->nq; ++k) {
      B.off[B.nb] = o;
      B.soc[B.nb++] = 1;
      o += D->q[k];
    }
    B.off[B.nb] = o;
  }
  double xr[GPSAFE_IPM_NMAX] = {0}, sr[GPSAFE_IPM_MMAX] = {0}, zr[GPSAFE_IPM_MMAX] = {0};
  int status;
  if (m == 0) { /* unconstrained (all free, no rows): one solve */
    double L[GPSAFE_IPM_NMAX * (GPSAFE_IPM_NMAX + 1)];
    memcpy(L, R->P, sizeof(double) * (size_t)(nf * nf));
    for (int a = 0; a < nf; ++a) xr[a] = -R->q[a];
    status = (nf == 0 || gpsafe_ipm_chol(L, nf)) ? 0 : 3;
    if (status == 0 && nf > 0) gpsafe_ipm_cholsolve(L, nf, xr);
    info[1] = 0;
    info[2] = info[3] = info[4] = 0.0;
  } else if (nf == 0) { /* everything pinned: feasibility only */
    status = 0;
    for (int i = 0; i < m; ++i) {
      sr[i] = R->h[i];
      zr[i] = 0.0;
    }
    if (gpsafe_ipm_min_margin(&B, sr) < 0.0) status = 2;
    info[1] = 0;
    info[2] = info[3] = info[4] = 0.0;
  } else {
    status = gpsafe_ipm_core(R, &B, D->max_iter, D->tol, xr, sr, zr, info);
    if (status != 2 && status != 4 && isfinite(gpsafe_ipm_amax(xr, nf)) && isfinite(gpsafe_ipm_amax(zr, m)))
      gpsafe_ipm_polish(R, &B, xr, sr, zr);
  }
  info[0] = status;
  /* map back */
  for (int i = 0; i < n; ++i) {
    x[i] = xf[i];
    zl[i] = zu[i] = 0.0;
  }
  for (int a = 0; a < nf; ++a) x[freeidx[a]] = xr[a];
  for (int k = 0; k < D->nl; ++k) z[k] = zr[k];
  {
    int r = D->nl;
    for (int a = 0; a < nf; ++a) {
      const int i = freeidx[a];
      if (isfinite(lb[i])) zl[i] = zr[r++];
      if (isfinite(ub[i])) zu[i] = zr[r++];
    }
    for (int k = D->nl; k < mG; ++k) z[k] = zr[r++];
  }
  if (m == 0) {
    for (int k = 0; k < mG; ++k) z[k] = 0.0;
  }
  /* multipliers of pinned inputs from stationarity: zl - zu = P x + q + G'z */
  for (int i = 0; i < n; ++i) {
    int pinned = 1;
    for (int a = 0; a < nf; ++a)
      if (freeidx[a] == i) pinned = 0;
    if (!pinned) continue;
    double r = q[i];
    for (int j = 0; j < n; ++j) r += P[i + j * n] * x[j];
    for (int k = 0; k < mG; ++k) r += G[k + i * mG] * z[k];
    zl[i] = r > 0.0 ? r : 0.0;
    zu[i] = r < 0.0 ? -r : 0.0;
  }
  return status;
}
#endif /* GPSAFE_CONIC_IPM_CORE */
