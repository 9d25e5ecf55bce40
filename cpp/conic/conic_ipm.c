/* gpsafe conic interior-point solver for the safety filter's programs (interface: conic_ipm.h).
 *
 *   minimise  1/2 x'Px + q'x   subject to   h - Gx in K,   lb <= x <= ub
 *
 * K = R+^nl x Q^{q_1} x ... x Q^{q_k} (second-order cones, first entry the "t" part).  No allocation
 * (the caller's workspace), every loop bounded: a primal-dual path-following method with
 * Nesterov-Todd scaling and Mehrotra's predictor-corrector (Vandenberghe, "The CVXOPT linear and
 * quadratic cone program solvers", 2010, sections 4-5).  The Newton system is reduced to the dense
 * variables: the separable ones (one G entry and a diagonal cost each) are eliminated blockwise,
 * so a program with thousands of barrier rows costs O(rows * nd^2) per iteration.  Inputs pinned by
 * their bounds (ub - lb tiny) are eliminated before solving, so a pinned box never leaves the method
 * without an interior; their multipliers are recovered from stationarity.  The answer is NOT trusted
 * by the caller: the filter verifies it.
 *
 * The same file is compiled into the filter library and into any C++ episode policy that embeds the
 * filter; the include guard lets several filters share one translation unit.
 */
#ifndef GPSAFE_CONIC_IPM_CORE
#define GPSAFE_CONIC_IPM_CORE
#include "conic_ipm.h"

#include <math.h>
#include <string.h>

/* ---------------------------------------------------------------- cone algebra on one block */
/* blocks: linear entries are blocks of size 1 with kind 0; SOCs kind 1 */
typedef struct {
  int nb;                    /* number of blocks */
  int nlin;                  /* the first nlin blocks are the linear entries 0..nlin-1 */
  const gpsafe_ipm_int* off; /* nb + 1 offsets */
  const gpsafe_ipm_int* soc; /* nb: 1 for a second-order cone */
} gpsafe_ipm_blocks;

/* NT scaling of one block: W = beta (2 v v' - J) for SOCs (v stored in w), sqrt(s/z) for linear entries */
typedef struct {
  double* beta; /* per block */
  double* w;    /* per entry: v (SOC) or the scaling sqrt(s/z) (linear) */
  double* wi;   /* linear entries: 1 / w */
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
  for (int i = 0; i < B->nlin; ++i) /* the linear entries first (blocks 0..nlin-1 are rows 0..nlin-1) */
    if (!(v[i] >= m)) m = v[i];
  for (int b = B->nlin; b < B->nb; ++b) {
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
  for (int i = 0; i < B->nlin; ++i) v[i] += t;
  for (int b = B->nlin; b < B->nb; ++b) v[B->off[b]] += t;
}

/* v := W v (inv = 0) or W^{-1} v (inv = 1) on the cone blocks only */
static void gpsafe_ipm_apply_cones(const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S, double* v, int inv) {
  for (int b = B->nlin; b < B->nb; ++b) {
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

/* v := W v (inv = 0) or W^{-1} v (inv = 1), blockwise; S NULL: the identity (the start's system) */
static void gpsafe_ipm_apply(const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S, double* v, int inv) {
  if (!S) return;
  const double* f = inv ? S->wi : S->w;
  for (int i = 0; i < B->nlin; ++i) v[i] *= f[i];
  gpsafe_ipm_apply_cones(B, S, v, inv);
}

/* Jordan product r = u o v */
static void gpsafe_ipm_jprod(const gpsafe_ipm_blocks* B, const double* u, const double* v, double* r) {
  for (int i = 0; i < B->nlin; ++i) r[i] = u[i] * v[i];
  for (int b = B->nlin; b < B->nb; ++b) {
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
  for (int i = 0; i < B->nlin; ++i) r[i] = d[i] / lam[i];
  for (int b = B->nlin; b < B->nb; ++b) {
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
  for (int i = 0; i < B->nlin; ++i)
    if (d[i] < 0.0) {
      const double t = -v[i] / d[i];
      if (t < a) a = t;
    }
  for (int b = B->nlin; b < B->nb; ++b) {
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
  for (int i = 0; i < B->nlin; ++i) {
    if (!(s[i] > 0.0 && z[i] > 0.0)) return 0;
    S->w[i] = sqrt(s[i] / z[i]);
    S->wi[i] = 1.0 / S->w[i];
    lam[i] = S->w[i] * z[i]; /* W z */
  }
  for (int b = B->nlin; b < B->nb; ++b) {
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
  gpsafe_ipm_apply_cones(B, S, lam, 0); /* W z (the linear entries are done) */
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

/* ---------------------------------------------------------------- the reduced problem
 * Free dense variables first (nd), then the separable ones (ns); rows: the linear rows of G (nl),
 * the box rows (free dense variables, then separable ones; dense part zero), the cones.  Row i's
 * separable entry is (sc[i], sv[i]) (sc = -1: none); bc[i] is the separable variable of row i's
 * block (a cone spreads its variable over all its rows under the scaling). */
typedef struct {
  int n, nd, ns, m, nl, nbox; /* variables, dense, separable, rows, linear rows of G, box rows */
  double* P;                  /* nd x nd row-major */
  const double* ps;           /* ns */
  double* q;                  /* n */
  double* G;                  /* dense part, column-major with leading dimension ld (>= m) */
  int ld;
  double* sv;           /* m */
  double* h;            /* m */
  gpsafe_ipm_int* sc;   /* m */
  gpsafe_ipm_int* bc;   /* m */
  gpsafe_ipm_int* slin; /* ns: 1 if the variable's G entry is on a linear row */
} gpsafe_ipm_problem;

/* the core's scratch, carved from the workspace once per solve */
typedef struct {
  gpsafe_ipm_scaling S;
  double *K, *Gt, *gts, *ksd, *kss, *own; /* the reduced Newton matrix and its parts */
  double *rx, *rz, *lam, *d, *dxa, *dza, *dsa, *dx, *dzc, *dsc, *u1, *u2, *col;
  double *t, *b1, *b2, *e1, *e2, *cx, *cz, *wb, *y; /* direction, KKT solves */
  double *ps1, *ps2, *ps3, *ps4;                    /* polishing / KKT norm scratch (m) */
} gpsafe_ipm_scratch;

/* y = G x (m rows); G column-major: every loop runs down a column (vectorised over rows) */
static void gpsafe_ipm_gmul(const gpsafe_ipm_problem* R, const double* x, double* y) {
  const int nd = R->nd, m = R->m;
  if (R->ns)
    for (int i = 0; i < m; ++i) y[i] = R->sc[i] >= 0 ? R->sv[i] * x[nd + R->sc[i]] : 0.0;
  else
    memset(y, 0, sizeof(double) * (size_t)m);
  for (int j = 0; j < nd; ++j) {
    const double* g = R->G + (long long)j * R->ld;
    const double xj = x[j];
    if (xj == 0.0) continue;
    for (int i = 0; i < m; ++i) y[i] += g[i] * xj;
  }
}

/* y = G'z (n) and, if a, a = |G|'|z| (the sizes of the terms) */
static void gpsafe_ipm_gtmul(const gpsafe_ipm_problem* R, const double* z, double* y, double* a) {
  const int nd = R->nd, m = R->m;
  for (int j = 0; j < nd; ++j) {
    const double* g = R->G + (long long)j * R->ld;
    double v = 0.0, w = 0.0;
    for (int i = 0; i < m; ++i) v += g[i] * z[i];
    if (a) {
      for (int i = 0; i < m; ++i) w += fabs(g[i] * z[i]);
      a[j] = w;
    }
    y[j] = v;
  }
  for (int j = nd; j < R->n; ++j) {
    y[j] = 0.0;
    if (a) a[j] = 0.0;
  }
  for (int i = 0; i < m && R->ns; ++i)
    if (R->sc[i] >= 0) {
      y[nd + R->sc[i]] += R->sv[i] * z[i];
      if (a) a[nd + R->sc[i]] += fabs(R->sv[i] * z[i]);
    }
}

/* y = P x and, if a, a += |P||x| termwise */
static void gpsafe_ipm_pmul(const gpsafe_ipm_problem* R, const double* x, double* y, double* a) {
  const int nd = R->nd;
  for (int j = 0; j < nd; ++j) {
    double v = 0.0;
    for (int k = 0; k < nd; ++k) {
      v += R->P[j * nd + k] * x[k];
      if (a) a[j] += fabs(R->P[j * nd + k] * x[k]);
    }
    y[j] = v;
  }
  for (int c = 0; c < R->ns; ++c) {
    y[nd + c] = R->ps[c] * x[nd + c];
    if (a) a[nd + c] += fabs(y[nd + c]);
  }
}

/* G entry (i, j) (polishing, small systems only) */
static double gpsafe_ipm_gij(const gpsafe_ipm_problem* R, int i, int j) {
  if (j < R->nd) return R->G[(long long)j * R->ld + i];
  return R->sc[i] == j - R->nd ? R->sv[i] : 0.0;
}

/* The reduced Newton matrix P + Gt'Gt, Gt = W^{-1} G (S NULL: W = I), as the Schur complement on
 * the dense variables: K = K_dd - sum_c k_c k_c' / kss_c with kss_c = ps_c + |W^{-1} g_c|^2 and
 * k_c = Gt_d' W^{-1} g_c.  A separable variable coupled to one linear row (a relaxed barrier row)
 * enters as the row's weight own_c / kss_c, without the cancellation of the two large terms. */
static int gpsafe_ipm_factor(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S,
                             gpsafe_ipm_scratch* X) {
  const int nd = R->nd, ns = R->ns, m = R->m;
  double* Gt = X->Gt;
  const int nlin = B->nlin;
  const long long ld = R->ld;
  for (int j = 0; j < nd; ++j) { /* Gt = W^{-1} G column by column (the same layout as G) */
    const double* g = R->G + j * ld;
    double* gt = Gt + j * ld;
    if (S)
      for (int i = 0; i < nlin; ++i) gt[i] = g[i] * S->wi[i];
    else
      for (int i = 0; i < nlin; ++i) gt[i] = g[i];
    for (int i = nlin; i < m; ++i) gt[i] = g[i];
    if (S && m > nlin) gpsafe_ipm_apply_cones(B, S, gt, 1);
  }
  for (int i = 0; i < m; ++i) X->gts[i] = R->sc[i] >= 0 ? R->sv[i] : 0.0;
  gpsafe_ipm_apply(B, S, X->gts, 1);
  for (int c = 0; c < ns; ++c) {
    X->own[c] = R->ps[c];
    X->kss[c] = 0.0;
    for (int j = 0; j < nd; ++j) X->ksd[(long long)c * nd + j] = 0.0;
  }
  for (int i = 0; i < m; ++i) {
    const gpsafe_ipm_int c = R->bc[i];
    if (c < 0) continue;
    const double g = X->gts[i];
    if (i >= R->nl && i < R->nl + R->nbox) {
      X->own[c] += g * g; /* a box row: no dense part */
      continue;
    }
    X->kss[c] += g * g;
    double* k = X->ksd + (long long)c * nd;
    for (int j = 0; j < nd; ++j) k[j] += g * Gt[j * ld + i];
  }
  for (int c = 0; c < ns; ++c) {
    X->kss[c] += X->own[c];
    if (!(X->kss[c] > 0.0) || !isfinite(X->kss[c])) return 0;
  }
  double* K = X->K;
  for (int i = 0; i < nd; ++i)
    for (int j = 0; j <= i; ++j) K[i * nd + j] = R->P[i * nd + j];
  double* wgt = X->col; /* row weights: 1, or a relaxed row's 1 - g^2 / kss = own / kss, exactly */
  for (int r = 0; r < m; ++r) {
    const gpsafe_ipm_int c = R->bc[r];
    wgt[r] = (c >= 0 && r < R->nl) ? X->own[c] / X->kss[c] : 1.0;
  }
  for (int i = 0; i < nd; ++i) {
    const double* gi = Gt + i * ld;
    for (int j = 0; j <= i; ++j) {
      const double* gj = Gt + j * ld;
      double v = 0.0;
      for (int r = 0; r < m; ++r) v += wgt[r] * gi[r] * gj[r];
      K[i * nd + j] += v;
    }
  }
  for (int c = 0; c < ns; ++c) {
    /* a cone's separable variable: subtract its rank-one term (linear rows are done above) */
    if (R->slin[c]) continue;
    const double* k = X->ksd + (long long)c * nd;
    for (int i = 0; i < nd; ++i)
      for (int j = 0; j <= i; ++j) K[i * nd + j] -= k[i] * k[j] / X->kss[c];
  }
  for (int i = 0; i < nd; ++i)
    for (int j = 0; j < i; ++j) K[j * nd + i] = K[i * nd + j];
  if (nd > 0 && !gpsafe_ipm_chol(K, nd)) return 0;
  return 1;
}

/* [P G'; G -W^2] [dx; dz] = [b1; b2] with the factored reduced matrix:
 * dx = K^{-1} (b1 + Gt' W^{-1} b2), dz = W^{-1} (Gt dx - W^{-1} b2) */
static void gpsafe_ipm_kkt_solve(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S,
                                 gpsafe_ipm_scratch* X, const double* b1, const double* b2, double* dx, double* dz) {
  const int nd = R->nd, ns = R->ns, m = R->m;
  const double* Gt = X->Gt;
  double* wb = X->wb;
  double* y = X->y;
  for (int i = 0; i < m; ++i) wb[i] = b2 ? b2[i] : 0.0;
  gpsafe_ipm_apply(B, S, wb, 1);
  const long long ld = R->ld;
  for (int j = 0; j < R->n; ++j) y[j] = b1[j];
  for (int j = 0; j < nd; ++j) {
    const double* gt = Gt + j * ld;
    double v = 0.0;
    for (int i = 0; i < m; ++i) v += gt[i] * wb[i];
    y[j] += v;
  }
  for (int i = 0; i < m && ns; ++i)
    if (R->bc[i] >= 0) y[nd + R->bc[i]] += X->gts[i] * wb[i];
  /* eliminate the separable variables, solve for the dense ones, back-substitute */
  for (int j = 0; j < nd; ++j) dx[j] = y[j];
  for (int c = 0; c < ns; ++c) {
    const double* k = X->ksd + (long long)c * nd;
    const double f = y[nd + c] / X->kss[c];
    for (int j = 0; j < nd; ++j) dx[j] -= k[j] * f;
  }
  if (nd > 0) gpsafe_ipm_cholsolve(X->K, nd, dx);
  for (int c = 0; c < ns; ++c) {
    const double* k = X->ksd + (long long)c * nd;
    dx[nd + c] = (y[nd + c] - gpsafe_ipm_dot(k, dx, nd)) / X->kss[c];
  }
  if (!dz) return;
  if (ns)
    for (int i = 0; i < m; ++i) dz[i] = (R->bc[i] >= 0 ? X->gts[i] * dx[nd + R->bc[i]] : 0.0) - wb[i];
  else
    for (int i = 0; i < m; ++i) dz[i] = -wb[i];
  for (int j = 0; j < nd; ++j) {
    const double* gt = Gt + j * ld;
    const double v = dx[j];
    for (int i = 0; i < m; ++i) dz[i] += gt[i] * v;
  }
  gpsafe_ipm_apply(B, S, dz, 1);
}

/* direction for the residuals (rx, rz) and the complementarity target d: dx, dz, ds.  Iterative
 * refinement on the unreduced system (up to 3 steps, only while digits are lost) keeps both residual
 * equations exact when W is badly conditioned near the solution; ds then comes from the primal
 * equation G dx + ds = -rz. */
static void gpsafe_ipm_direction(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, const gpsafe_ipm_scaling* S,
                                 gpsafe_ipm_scratch* X, const double* lam, const double* rx, const double* rz,
                                 const double* dtarget, int refine, double* dx, double* dz, double* ds) {
  const int n = R->n, m = R->m;
  double *t = X->t, *b1 = X->b1, *b2 = X->b2, *e1 = X->e1, *e2 = X->e2, *cx = X->cx, *cz = X->cz;
  gpsafe_ipm_jdiv(B, lam, dtarget, t); /* t = lambda \ d */
  memcpy(b2, t, sizeof(double) * (size_t)m);
  gpsafe_ipm_apply(B, S, b2, 0); /* W t */
  for (int i = 0; i < m; ++i) b2[i] = -rz[i] - b2[i];
  for (int j = 0; j < n; ++j) b1[j] = -rx[j];
  gpsafe_ipm_kkt_solve(R, B, S, X, b1, b2, dx, dz);
  const double bscale = fmax(gpsafe_ipm_amax(b1, n), gpsafe_ipm_amax(b2, m));
  for (int ref = 0; ref < refine; ++ref) {
    gpsafe_ipm_pmul(R, dx, e1, 0);
    gpsafe_ipm_gtmul(R, dz, cx, 0);
    for (int j = 0; j < n; ++j) e1[j] = b1[j] - e1[j] - cx[j];
    memcpy(e2, dz, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, S, e2, 0);
    gpsafe_ipm_apply(B, S, e2, 0); /* W^2 dz */
    gpsafe_ipm_gmul(R, dx, cz);
    for (int i = 0; i < m; ++i) e2[i] = b2[i] + e2[i] - cz[i];
    /* refine only when the solve lost digits (badly conditioned W near the solution) */
    if (fmax(gpsafe_ipm_amax(e1, n), gpsafe_ipm_amax(e2, m)) <= 1e-13 * bscale) break;
    gpsafe_ipm_kkt_solve(R, B, S, X, e1, e2, cx, cz);
    for (int j = 0; j < n; ++j) dx[j] += cx[j];
    for (int i = 0; i < m; ++i) dz[i] += cz[i];
  }
  gpsafe_ipm_gmul(R, dx, ds);
  for (int i = 0; i < m; ++i) ds[i] = -rz[i] - ds[i];
}

/* The core method on the reduced problem. x (n), s, z (m) out; returns the status. */
static int gpsafe_ipm_core(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, gpsafe_ipm_scratch* X, int max_iter,
                           double tol, double* x, double* s, double* z, double* info) {
  const int n = R->n, m = R->m;
  double *rx = X->rx, *rz = X->rz, *lam = X->lam, *d = X->d, *dxa = X->dxa, *dza = X->dza, *dsa = X->dsa;
  double *dx = X->dx, *dzc = X->dzc, *dsc = X->dsc, *u1 = X->u1, *u2 = X->u2;
  gpsafe_ipm_scaling* S = &X->S;
  const double hn = fmax(1.0, gpsafe_ipm_amax(R->h, m));
  int nu = B->nb; /* degree of the cone */
  info[1] = 0.0;
  /* start: x = argmin 1/2 x'Px + q'x + 1/2 |Gx - h|^2; s = h - Gx, z = -s, both shifted inside */
  if (!gpsafe_ipm_factor(R, B, 0, X)) return 3;
  for (int j = 0; j < n; ++j) rx[j] = -R->q[j];
  gpsafe_ipm_kkt_solve(R, B, 0, X, rx, R->h, x, 0);
  gpsafe_ipm_gmul(R, x, s);
  for (int k = 0; k < m; ++k) {
    s[k] = R->h[k] - s[k];
    z[k] = -s[k];
  }
  {
    const double ts = -gpsafe_ipm_min_margin(B, s), tz = -gpsafe_ipm_min_margin(B, z);
    const double ns = fmax(1.0, gpsafe_ipm_amax(s, m)), nz = fmax(1.0, gpsafe_ipm_amax(z, m));
    if (ts >= -1e-8 * ns) gpsafe_ipm_add_e(B, s, 1.0 + ts);
    if (tz >= -1e-8 * nz) gpsafe_ipm_add_e(B, z, 1.0 + tz);
  }
  int status = 1;
  for (int it = 0; it <= max_iter; ++it) {
    /* residuals; the dual one per component, relative to the size of its terms (at least 1) */
    double dres = 0.0;
    gpsafe_ipm_gtmul(R, z, rx, dxa); /* dxa: |G|'|z| */
    for (int j = 0; j < n; ++j) dxa[j] += fabs(R->q[j]);
    gpsafe_ipm_pmul(R, x, dx, dxa); /* dx: P x; dxa += |P||x| */
    for (int j = 0; j < n; ++j) {
      rx[j] += R->q[j] + dx[j];
      dres = fmax(dres, fabs(rx[j]) / fmax(1.0, dxa[j]));
    }
    gpsafe_ipm_gmul(R, x, rz);
    for (int i = 0; i < m; ++i) rz[i] += s[i] - R->h[i];
    const double gap = gpsafe_ipm_dot(s, z, m);
    const double pcost = gpsafe_ipm_dot(R->q, x, n) + 0.5 * gpsafe_ipm_dot(x, dx, n);
    const double pres = gpsafe_ipm_amax(rz, m) / hn;
    info[1] = it;
    info[2] = pres;
    info[3] = dres;
    info[4] = gap;
    if (!(isfinite(pres) && isfinite(dres) && isfinite(gap) && isfinite(pcost))) return 3;
    /* complementarity as the Jordan product s o z (its vector part aligns z with s on an active
     * cone; the gap s'z alone tolerates a misalignment of order sqrt(gap)) */
    gpsafe_ipm_jprod(B, s, z, d);
    /* per block, relative to the multiplier's size (at least 1); no division in the row loop (it
     * dominated an iteration with hundreds of rows); NaN compares false: never converged */
    int comp_ok = 1;
    for (int i = 0; i < B->nlin; ++i) {
      const double za = fabs(z[i]);
      comp_ok &= fabs(d[i]) <= tol * (za > 1.0 ? za : 1.0);
    }
    for (int b = B->nlin; b < B->nb; ++b) {
      const int o = (int)B->off[b], k = (int)B->off[b + 1] - o;
      comp_ok &= gpsafe_ipm_amax(d + o, k) <= tol * fmax(1.0, gpsafe_ipm_amax(z + o, k));
    }
    if (pres <= tol && dres <= tol && gap <= tol * fmax(1.0, fabs(pcost)) && comp_ok) {
      status = 0;
      break;
    }
    /* primal infeasibility certificate: z in K*, G'z ~ 0, h'z < 0 */
    {
      const double hz = gpsafe_ipm_dot(R->h, z, m);
      if (hz < 0.0) {
        gpsafe_ipm_gtmul(R, z, dx, 0);
        if (gpsafe_ipm_amax(dx, n) <= 1e-10 * (-hz)) {
          status = 2;
          break;
        }
      }
    }
    if (it == max_iter) break;
    if (!gpsafe_ipm_nt(B, s, z, S, lam)) return 3;
    if (!gpsafe_ipm_factor(R, B, S, X)) return 3;
    /* predictor: d = -lambda o lambda */
    gpsafe_ipm_jprod(B, lam, lam, d);
    for (int i = 0; i < m; ++i) d[i] = -d[i];
    /* the scaling is badly conditioned only near the end: refine the Newton systems there */
    const int refine = gap / nu < 1e-5 ? 3 : 0;
    gpsafe_ipm_direction(R, B, S, X, lam, rx, rz, d, refine, dxa, dza, dsa);
    const double aa = fmin(gpsafe_ipm_step(B, s, dsa, 1.0), gpsafe_ipm_step(B, z, dza, 1.0));
    const double mu = gap / nu;
    double sigma = 1.0 - aa;
    sigma = sigma * sigma * sigma;
    if (sigma < 0.0) sigma = 0.0;
    if (sigma > 1.0) sigma = 1.0;
    /* corrector: d = sigma mu e - lambda o lambda - (W^{-1} ds_a) o (W dz_a) */
    memcpy(u1, dsa, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, S, u1, 1);
    memcpy(u2, dza, sizeof(double) * (size_t)m);
    gpsafe_ipm_apply(B, S, u2, 0);
    gpsafe_ipm_jprod(B, u1, u2, dsc);
    gpsafe_ipm_jprod(B, lam, lam, d);
    for (int i = 0; i < m; ++i) d[i] = -d[i] - dsc[i];
    gpsafe_ipm_add_e(B, d, sigma * mu);
    gpsafe_ipm_direction(R, B, S, X, lam, rx, rz, d, refine, dx, dzc, dsc);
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
 * (row: z > s, or z / s > sqrt(mu) when that is not accepted; cone: inactive, active on its boundary (t = |v| > 0), or
 * active at its apex (s = 0)) and solves the equality KKT conditions of that set by Newton's method (3 steps).  The
 * polished point replaces the answer only if it is consistent (inactive blocks still feasible,
 * multipliers in the dual cone) and its KKT residual is smaller.  Only small systems are polished
 * (variables + active multipliers <= GPSAFE_IPM_PMAX). */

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

/* KKT residual of (x, z): stationarity, complementarity, violation (scratch: X->ps3, ps4, cx, cz) */
static double gpsafe_ipm_kkt_norm(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, gpsafe_ipm_scratch* X,
                                  const double* x, const double* z) {
  const int n = R->n, m = R->m;
  double *s = X->ps3, *jz = X->ps4, *g = X->cx, *den = X->cz, r = 0.0;
  gpsafe_ipm_gmul(R, x, s);
  for (int i = 0; i < m; ++i) s[i] = R->h[i] - s[i];
  gpsafe_ipm_gtmul(R, z, g, den);
  for (int j = 0; j < n; ++j) den[j] += fabs(R->q[j]);
  gpsafe_ipm_pmul(R, x, X->e1, den);
  for (int j = 0; j < n; ++j) r = fmax(r, fabs(R->q[j] + X->e1[j] + g[j]) / fmax(1.0, den[j]));
  gpsafe_ipm_jprod(B, s, z, jz);
  for (int b = 0; b < B->nb; ++b) {
    const int o = (int)B->off[b], k = (int)B->off[b + 1] - o;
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

/* one guess: a row is active when z > ratio s; 1 if the polished point replaced the answer */
static int gpsafe_ipm_polish_set(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, gpsafe_ipm_scratch* X,
                                 double* x, double* s, double* z, double ratio) {
  const int n = R->n, m = R->m;
  if (n >= GPSAFE_IPM_PMAX) return 0;
  /* the active blocks: kind 1 active row / boundary cone, 2 apex cone; idx: first multiplier */
  int act[GPSAFE_IPM_PMAX], kind[GPSAFE_IPM_PMAX], idx[GPSAFE_IPM_PMAX], na = 0, nvar = n;
  for (int b = 0; b < B->nb; ++b) {
    const int o = (int)B->off[b], k = (int)B->off[b + 1] - o;
    int kd;
    if (!B->soc[b]) {
      kd = z[o] > ratio * s[o] ? 1 : 0;
    } else {
      double ns = 0.0, nz = 0.0;
      for (int i = 1; i < k; ++i) {
        ns += s[o + i] * s[o + i];
        nz += z[o + i] * z[o + i];
      }
      ns = sqrt(ns);
      nz = sqrt(nz);
      if (s[o] - ns >= z[o])
        kd = 0; /* slack margin dominates the multiplier: inactive */
      else if (s[o] <= z[o] - nz || k == 1)
        kd = 2; /* slack smaller than the multiplier's interiority: apex */
      else
        kd = 1; /* boundary */
    }
    if (kd == 0) continue;
    const int add = (B->soc[b] && kd == 2) ? k : 1;
    if (na >= GPSAFE_IPM_PMAX || nvar + add > GPSAFE_IPM_PMAX) return 0;
    act[na] = b;
    kind[na] = kd;
    idx[na++] = nvar;
    nvar += add;
  }
  if (nvar == n) return 0;
  double y[GPSAFE_IPM_PMAX], J[GPSAFE_IPM_PMAX * GPSAFE_IPM_PMAX], F[GPSAFE_IPM_PMAX];
  double* zn = X->ps1;
  double* sv = X->ps2;
  for (int j = 0; j < n; ++j) y[j] = x[j];
  for (int a = 0; a < na; ++a) {
    const int b = act[a], o = (int)B->off[b], k = (int)B->off[b + 1] - o;
    if (kind[a] == 1) y[idx[a]] = z[o];
    if (kind[a] == 2)
      for (int i = 0; i < k; ++i) y[idx[a] + i] = z[o + i];
  }
  for (int it = 0; it < 3; ++it) {
    gpsafe_ipm_gmul(R, y, sv);
    for (int i = 0; i < m; ++i) sv[i] = R->h[i] - sv[i];
    memset(J, 0, sizeof(double) * (size_t)(nvar * nvar));
    gpsafe_ipm_pmul(R, y, F, 0);
    for (int j = 0; j < n; ++j) {
      F[j] += R->q[j];
      if (j < R->nd)
        for (int k = 0; k < R->nd; ++k) J[j * nvar + k] = R->P[j * R->nd + k];
      else
        J[j * nvar + j] = R->ps[j - R->nd];
    }
    for (int a = 0; a < na; ++a) {
      const int b = act[a], o = (int)B->off[b], k = (int)B->off[b + 1] - o, c = idx[a];
      if (!B->soc[b] || kind[a] == 2) { /* equalities s = 0 with free multipliers */
        for (int i = 0; i < k; ++i) {
          const double lam = y[c + i];
          for (int j = 0; j < n; ++j) {
            const double g = gpsafe_ipm_gij(R, o + i, j);
            F[j] += g * lam;
            J[j * nvar + c + i] = g;
            J[(c + i) * nvar + j] = -g;
          }
          F[c + i] = sv[o + i];
        }
        continue;
      }
      /* boundary cone: t - |v| = 0, multiplier nu, z = nu (1, -v/|v|) */
      double nv = 0.0;
      for (int i = 1; i < k; ++i) nv += sv[o + i] * sv[o + i];
      nv = sqrt(nv);
      if (!(nv > 0.0)) return 0;
      const double nu = y[c];
      double grad[GPSAFE_IPM_PMAX]; /* d(t - |v|)/dx = -G_t + vhat' G_v */
      for (int j = 0; j < n; ++j) {
        double v = -gpsafe_ipm_gij(R, o, j);
        for (int i = 1; i < k; ++i) v += sv[o + i] / nv * gpsafe_ipm_gij(R, o + i, j);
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
            const double gj = gpsafe_ipm_gij(R, o + i, j), gl = gpsafe_ipm_gij(R, o + i, l);
            gg += gj * gl;
            gv += gj * sv[o + i];
            lv += gl * sv[o + i];
          }
          J[j * nvar + l] += nu * (gg - gv * lv / (nv * nv)) / nv;
        }
    }
    for (int i = 0; i < nvar; ++i) F[i] = -F[i];
    if (!gpsafe_ipm_lu_solve(J, F, nvar)) return 0;
    for (int i = 0; i < nvar; ++i) y[i] += F[i];
  }
  /* the polished multipliers in the conic convention, then accept only if consistent and better */
  gpsafe_ipm_gmul(R, y, sv);
  for (int i = 0; i < m; ++i) {
    sv[i] = R->h[i] - sv[i];
    zn[i] = 0.0;
  }
  for (int a = 0; a < na; ++a) {
    const int b = act[a], o = (int)B->off[b], k = (int)B->off[b + 1] - o, c = idx[a];
    if (!B->soc[b] || kind[a] == 2) {
      for (int i = 0; i < k; ++i) zn[o + i] = y[c + i];
    } else {
      double nv = 0.0;
      for (int i = 1; i < k; ++i) nv += sv[o + i] * sv[o + i];
      nv = sqrt(nv);
      if (!(nv > 0.0)) return 0;
      zn[o] = y[c];
      for (int i = 1; i < k; ++i) zn[o + i] = -y[c] * sv[o + i] / nv;
    }
  }
  /* dual feasibility (the Newton step knows no signs) */
  const double zscale = fmax(1.0, gpsafe_ipm_amax(zn, m));
  if (gpsafe_ipm_min_margin(B, zn) < -1e-12 * zscale) return 0;
  const double before = gpsafe_ipm_kkt_norm(R, B, X, x, z), after = gpsafe_ipm_kkt_norm(R, B, X, y, zn);
  if (!(after < before)) return 0;
  for (int j = 0; j < n; ++j) x[j] = y[j];
  for (int i = 0; i < m; ++i) {
    s[i] = sv[i];
    z[i] = zn[i];
  }
  return 1;
}

/* Polish with the guess z > s; if that is not accepted, once more with rows whose z/s is above
 * sqrt(mu) also active.  Near the answer an active row's z/s grows like z*^2/mu and an inactive
 * one's falls like mu/s*^2: a row with a small multiplier (z* ~ 1e-4, the second-to-last step of
 * an input at its bound) is active by the second guess long before z > s.  Without it an iterate
 * that stopped early (the Newton matrix of a row with z/s ~ 1e17 beside one with z/s ~ 0.3 is
 * singular in floating point) was left unpolished, and rounding decided whether a step was verified
 * (issue 26: the Python step and the C++ episode parted at one such step). */
static void gpsafe_ipm_polish(const gpsafe_ipm_problem* R, const gpsafe_ipm_blocks* B, gpsafe_ipm_scratch* X, double* x,
                              double* s, double* z) {
  if (gpsafe_ipm_polish_set(R, B, X, x, s, z, 1.0)) return;
  const int m = R->m;
  const double mu = gpsafe_ipm_dot(s, z, m) / (B->nb > 0 ? B->nb : 1);
  if (!(mu > 0.0 && mu < 1.0)) return;
  const double ratio = sqrt(mu);
  int differs = 0; /* only when the second guess is another set */
  for (int i = 0; i < B->nlin; ++i) differs |= z[i] > ratio * s[i] && !(z[i] > s[i]);
  if (differs) gpsafe_ipm_polish_set(R, B, X, x, s, z, ratio);
}

/* ---------------------------------------------------------------- workspace */
typedef struct {
  double* w;
  gpsafe_ipm_int* iw;
  long long nw, niw; /* used so far */
} gpsafe_ipm_arena;

static double* gpsafe_ipm_take(gpsafe_ipm_arena* A, long long k) {
  double* p = A->w ? A->w + A->nw : 0;
  A->nw += k > 0 ? k : 0;
  return p;
}

static gpsafe_ipm_int* gpsafe_ipm_takei(gpsafe_ipm_arena* A, long long k) {
  gpsafe_ipm_int* p = A->iw ? A->iw + A->niw : 0;
  A->niw += k > 0 ? k : 0;
  return p;
}

/* carve every array of one solve (w == 0: only count) */
static void gpsafe_ipm_carve(const gpsafe_ipm_dims* D, gpsafe_ipm_arena* A, gpsafe_ipm_problem* R, gpsafe_ipm_blocks* B,
                             gpsafe_ipm_scratch* X, double** xr, double** sr, double** zr, double** xf,
                             gpsafe_ipm_int** freeidx, gpsafe_ipm_int** rowsep) {
  const long long n = D->n, ns = D->ns, nd = n - ns;
  long long mG = D->nl;
  for (int k = 0; k < D->nq; ++k) mG += D->q[k];
  const long long M = mG + 2 * n; /* rows including the box */
  R->P = gpsafe_ipm_take(A, nd * nd);
  R->q = gpsafe_ipm_take(A, n);
  R->G = gpsafe_ipm_take(A, M * nd);
  R->ld = (int)M;
  R->sv = gpsafe_ipm_take(A, M);
  R->h = gpsafe_ipm_take(A, M);
  R->sc = gpsafe_ipm_takei(A, M);
  R->bc = gpsafe_ipm_takei(A, M);
  R->slin = gpsafe_ipm_takei(A, ns);
  B->off = gpsafe_ipm_takei(A, M + 1);
  B->soc = gpsafe_ipm_takei(A, M);
  X->S.beta = gpsafe_ipm_take(A, M);
  X->S.w = gpsafe_ipm_take(A, M);
  X->S.wi = gpsafe_ipm_take(A, M);
  X->K = gpsafe_ipm_take(A, nd * (nd + 1));
  X->Gt = gpsafe_ipm_take(A, M * nd);
  X->ksd = gpsafe_ipm_take(A, ns * nd);
  X->kss = gpsafe_ipm_take(A, ns);
  X->own = gpsafe_ipm_take(A, ns);
  double** perm[] = {&X->gts, &X->rz, &X->lam, &X->d,  &X->dza, &X->dsa, &X->dzc, &X->dsc, &X->u1,  &X->u2, &X->col,
                     &X->t,   &X->b2, &X->e2,  &X->cz, &X->wb,  &X->ps1, &X->ps2, &X->ps3, &X->ps4, sr,     zr};
  for (size_t i = 0; i < sizeof(perm) / sizeof(perm[0]); ++i) *perm[i] = gpsafe_ipm_take(A, M);
  double** pern[] = {&X->rx, &X->dxa, &X->dx, &X->b1, &X->e1, &X->cx, &X->y, xr, xf};
  for (size_t i = 0; i < sizeof(pern) / sizeof(pern[0]); ++i) *pern[i] = gpsafe_ipm_take(A, n);
  *freeidx = gpsafe_ipm_takei(A, nd);
  *rowsep = gpsafe_ipm_takei(A, 2 * mG); /* the separable variable of each row, then its reduced row */
}

static void gpsafe_ipm_work(const gpsafe_ipm_dims* D, long long* n_w, long long* n_iw) {
  gpsafe_ipm_arena A = {0, 0, 0, 0};
  gpsafe_ipm_problem R;
  gpsafe_ipm_blocks B;
  gpsafe_ipm_scratch X;
  double *xr, *sr, *zr, *xf;
  gpsafe_ipm_int *fi, *rs;
  gpsafe_ipm_carve(D, &A, &R, &B, &X, &xr, &sr, &zr, &xf, &fi, &rs);
  *n_w = A.nw;
  *n_iw = A.niw;
}

/* ---------------------------------------------------------------- screening
 * A row (or cone) that holds strictly at every point of the box is implied by the box: it can never
 * be active, its multiplier is 0, and it is left out of the iterations (an obstacle far away).  Exact,
 * not a heuristic: the bound below is a rigorous interval of the row's value over the box (and over
 * the separable variable's own bounds); the caller's verification still checks every row.
 * [lo, hi] of h_k - G_k x - gs e over the box; scale: the sizes of its terms. */
static void gpsafe_ipm_row_range(const gpsafe_ipm_dims* D, int mG, const double* G, const double* gs, const double* h,
                                 const double* lb, const double* ub, const gpsafe_ipm_int* rowsep, int k, double* lo,
                                 double* hi, double* scale) {
  const int nd = D->n - D->ns;
  double l = h[k], u = h[k], sc = fabs(h[k]);
  for (int j = 0; j <= nd; ++j) {
    double g;
    int v;
    if (j < nd) {
      g = G[k + (long long)j * mG];
      v = j;
    } else {
      if (rowsep[k] < 0) break;
      g = gs[rowsep[k]];
      v = nd + (int)rowsep[k];
    }
    if (g == 0.0) continue;
    const double a = -g * lb[v], b = -g * ub[v]; /* +-inf for an unbounded side */
    l += fmin(a, b);
    u += fmax(a, b);
    const double U = fmax(fabs(lb[v]), fabs(ub[v]));
    if (isfinite(U)) sc += fabs(g) * U;
  }
  *lo = l;
  *hi = u;
  *scale = sc;
}

/* 1 if linear row k (cone = 0) or the cone of rows k..k+dim-1 holds strictly over the whole box */
static int gpsafe_ipm_implied(const gpsafe_ipm_dims* D, int mG, const double* G, const double* gs, const double* h,
                              const double* lb, const double* ub, const gpsafe_ipm_int* rowsep, int k, int dim) {
  double lo, hi, sc;
  gpsafe_ipm_row_range(D, mG, G, gs, h, lb, ub, rowsep, k, &lo, &hi, &sc);
  double t = lo, vv = 0.0, scale = sc;
  for (int i = 1; i < dim; ++i) { /* |v| <= |(max |v_i|)_i| over the box */
    gpsafe_ipm_row_range(D, mG, G, gs, h, lb, ub, rowsep, k + i, &lo, &hi, &sc);
    const double mx = fmax(fabs(lo), fabs(hi));
    vv += mx * mx;
    scale += sc;
  }
  const double margin = t - sqrt(vv);
  return margin > 1e-12 * scale && isfinite(margin); /* NaN (inf - inf) or unbounded: not implied */
}

/* ---------------------------------------------------------------- the solve */
static int gpsafe_ipm_solve(const gpsafe_ipm_dims* D, const double* P, const double* ps, const double* q,
                            const double* G, const double* gs, const double* h, const double* lb, const double* ub,
                            double* x, double* z, double* zl, double* zu, double* info, double* w, gpsafe_ipm_int* iw) {
  static const double nan_ = NAN;
  const int n = D->n, ns = D->ns, ndD = D->n - D->ns;
  int mG = D->nl;
  for (int i = 0; i < 5; ++i) info[i] = nan_;
  info[0] = 4;
  if (n < 1 || ns < 0 || ns > n || ndD > GPSAFE_IPM_DMAX || D->nl < 0 || D->nq < 0 || !w || !iw) return 4;
  for (int k = 0; k < D->nq; ++k) {
    if (D->q[k] < 1) return 4;
    mG += D->q[k];
  }
  for (int i = 0; i < n; ++i) x[i] = zl[i] = zu[i] = nan_;
  for (int i = 0; i < mG; ++i) z[i] = nan_;
  /* finite data, consistent box */
  for (int i = 0; i < ndD * ndD; ++i)
    if (!isfinite(P[i])) return 4;
  for (int i = 0; i < ns; ++i)
    if (!isfinite(ps[i]) || ps[i] < 0.0 || !isfinite(gs[i]) || !(lb[ndD + i] < ub[ndD + i])) return 4;
  for (int i = 0; i < n; ++i)
    if (!isfinite(q[i]) || isnan(lb[i]) || isnan(ub[i]) || lb[i] > ub[i] || lb[i] == INFINITY || ub[i] == -INFINITY)
      return 4;
  for (long long i = 0; i < (long long)mG * ndD; ++i)
    if (!isfinite(G[i])) return 4;
  for (int i = 0; i < mG; ++i)
    if (!isfinite(h[i])) return 4;

  gpsafe_ipm_arena A = {w, iw, 0, 0};
  gpsafe_ipm_problem R_local; /* on the stack, arrays in the workspace: re-entrant */
  gpsafe_ipm_problem* R = &R_local;
  gpsafe_ipm_blocks B;
  gpsafe_ipm_scratch X;
  double *xr, *sr, *zr, *xf;
  gpsafe_ipm_int *freeidx, *rowsep;
  gpsafe_ipm_carve(D, &A, R, &B, &X, &xr, &sr, &zr, &xf, &freeidx, &rowsep);
  /* separable entries: one per variable, at most one per block of G */
  for (int i = 0; i < mG; ++i) rowsep[i] = -1;
  for (int c = 0; c < ns; ++c) {
    const int r = D->srow[c];
    if (r < 0 || r >= mG || rowsep[r] >= 0) return 4;
    rowsep[r] = c;
  }
  {
    int o = D->nl;
    for (int k = 0; k < D->nq; ++k) {
      int cnt = 0;
      for (int i = 0; i < D->q[k]; ++i) cnt += rowsep[o + i] >= 0;
      if (cnt > 1) return 4;
      o += D->q[k];
    }
  }
  info[0] = nan_;

  /* pinned dense inputs are eliminated */
  int nf = 0;
  for (int i = 0; i < ndD; ++i) {
    const int fin = isfinite(lb[i]) && isfinite(ub[i]);
    if (fin && ub[i] - lb[i] <= 1e-12 * fmax(1.0, fmax(fabs(lb[i]), fabs(ub[i])))) {
      xf[i] = 0.5 * (lb[i] + ub[i]);
    } else {
      xf[i] = 0.0;
      freeidx[nf++] = i;
    }
  }
  for (int i = ndD; i < n; ++i) xf[i] = 0.0;
  R->nd = nf;
  R->ns = ns;
  R->n = nf + ns;
  R->ps = ps;
  for (int a = 0; a < nf; ++a) {
    const int i = (int)freeidx[a];
    double v = q[i];
    for (int j = 0; j < ndD; ++j) v += P[i + j * ndD] * xf[j]; /* fixed part (xf = 0 on free entries) */
    R->q[a] = v;
    for (int b = 0; b < nf; ++b) R->P[a * nf + b] = 0.5 * (P[i + freeidx[b] * ndD] + P[freeidx[b] + i * ndD]);
  }
  for (int c = 0; c < ns; ++c) R->q[nf + c] = q[ndD + c];
  /* rows: linear rows of G, then the box rows (free dense, then separable), then the cones */
  int m = 0;
#define GPSAFE_IPM_GROW(k)                                                                             \
  do {                                                                                                 \
    double v_ = h[k];                                                                                  \
    for (int j = 0; j < ndD; ++j) v_ -= G[(k) + (long long)j * mG] * xf[j];                            \
    R->h[m] = v_;                                                                                      \
    for (int a = 0; a < nf; ++a) R->G[(long long)a * R->ld + m] = G[(k) + (long long)freeidx[a] * mG]; \
    R->sc[m] = rowsep[k];                                                                              \
    R->sv[m] = rowsep[k] >= 0 ? gs[rowsep[k]] : 0.0;                                                   \
  } while (0)
  gpsafe_ipm_int* rmap = rowsep + mG; /* row of G -> row of the reduced problem, -1 if implied */
  for (int k = 0; k < D->nl; ++k) {
    rmap[k] = -1;
    if (gpsafe_ipm_implied(D, mG, G, gs, h, lb, ub, rowsep, k, 1)) continue;
    rmap[k] = m;
    GPSAFE_IPM_GROW(k);
    ++m;
  }
  R->nl = m;
  for (int a = 0; a < nf + ns; ++a) {
    const int i = a < nf ? (int)freeidx[a] : ndD + (a - nf);
    for (int side = 0; side < 2; ++side) {
      const double bnd = side ? ub[i] : lb[i];
      if (!isfinite(bnd)) continue;
      /* x - lb >= 0: h = -lb, G = -e_i; ub - x >= 0: h = ub, G = e_i */
      for (int b = 0; b < nf; ++b) R->G[(long long)b * R->ld + m] = 0.0;
      R->sc[m] = -1;
      R->sv[m] = 0.0;
      if (a < nf) {
        R->G[(long long)a * R->ld + m] = side ? 1.0 : -1.0;
      } else {
        R->sc[m] = a - nf;
        R->sv[m] = side ? 1.0 : -1.0;
      }
      R->h[m++] = side ? bnd : -bnd;
    }
  }
  const int nlin = m;
  R->nbox = nlin - R->nl;
  for (int c = 0, k = D->nl; c < D->nq; k += D->q[c++]) {
    const int keep = !gpsafe_ipm_implied(D, mG, G, gs, h, lb, ub, rowsep, k, D->q[c]);
    for (int i = k; i < k + D->q[c]; ++i) {
      rmap[i] = keep ? m : -1;
      if (!keep) continue;
      GPSAFE_IPM_GROW(i);
      ++m;
    }
  }
#undef GPSAFE_IPM_GROW
  R->m = m;
  /* blocks; the separable variable of each block; which variables sit on a linear row */
  B.nb = 0;
  B.nlin = nlin;
  {
    gpsafe_ipm_int* off = (gpsafe_ipm_int*)B.off;
    gpsafe_ipm_int* soc = (gpsafe_ipm_int*)B.soc;
    for (int i = 0; i < nlin; ++i) {
      off[B.nb] = i;
      soc[B.nb++] = 0;
      R->bc[i] = R->sc[i];
    }
    int o = nlin;
    for (int k = 0, og = D->nl; k < D->nq; og += D->q[k++]) {
      if (rmap[og] < 0) continue; /* an implied cone */
      off[B.nb] = o;
      soc[B.nb++] = 1;
      gpsafe_ipm_int c = -1;
      for (int i = 0; i < D->q[k]; ++i)
        if (R->sc[o + i] >= 0) c = R->sc[o + i];
      for (int i = 0; i < D->q[k]; ++i) R->bc[o + i] = c;
      o += D->q[k];
    }
    off[B.nb] = o;
  }
  for (int c = 0; c < ns; ++c) R->slin[c] = D->srow[c] < D->nl;
  for (int i = 0; i < R->n; ++i) xr[i] = 0.0;
  for (int i = 0; i < m; ++i) sr[i] = zr[i] = 0.0;
  int status;
  if (m == 0) { /* unconstrained (no rows at all): one solve */
    for (int a = 0; a < R->n; ++a) X.rx[a] = -R->q[a];
    status = gpsafe_ipm_factor(R, &B, 0, &X) ? 0 : 3;
    if (status == 0) gpsafe_ipm_kkt_solve(R, &B, 0, &X, X.rx, 0, xr, 0);
    info[1] = 0;
    info[2] = info[3] = info[4] = 0.0;
  } else if (R->n == 0) { /* everything pinned: feasibility only */
    status = 0;
    for (int i = 0; i < m; ++i) {
      sr[i] = R->h[i];
      zr[i] = 0.0;
    }
    if (gpsafe_ipm_min_margin(&B, sr) < 0.0) status = 2;
    info[1] = 0;
    info[2] = info[3] = info[4] = 0.0;
  } else {
    status = gpsafe_ipm_core(R, &B, &X, D->max_iter, D->tol, xr, sr, zr, info);
    if (status != 2 && status != 4 && isfinite(gpsafe_ipm_amax(xr, R->n)) && isfinite(gpsafe_ipm_amax(zr, m)))
      gpsafe_ipm_polish(R, &B, &X, xr, sr, zr);
  }
  info[0] = status;
  /* map back */
  for (int i = 0; i < n; ++i) {
    x[i] = xf[i];
    zl[i] = zu[i] = 0.0;
  }
  for (int a = 0; a < nf; ++a) x[freeidx[a]] = xr[a];
  for (int c = 0; c < ns; ++c) x[ndD + c] = xr[nf + c];
  {
    int r = R->nl; /* the box rows follow the kept linear rows */
    for (int a = 0; a < nf + ns; ++a) {
      const int i = a < nf ? (int)freeidx[a] : ndD + (a - nf);
      if (isfinite(lb[i])) zl[i] = zr[r++];
      if (isfinite(ub[i])) zu[i] = zr[r++];
    }
    for (int k = 0; k < mG; ++k) z[k] = rmap[k] >= 0 ? zr[rmap[k]] : 0.0; /* implied rows: 0 */
  }
  if (m == 0) {
    for (int k = 0; k < mG; ++k) z[k] = 0.0;
  }
  /* multipliers of pinned inputs from stationarity: zl - zu = P x + q + G'z */
  for (int i = 0, a = 0; i < ndD; ++i) {
    if (a < nf && freeidx[a] == i) {
      ++a;
      continue;
    }
    double r = q[i];
    for (int j = 0; j < ndD; ++j) r += P[i + j * ndD] * x[j];
    for (int k = 0; k < mG; ++k) r += G[k + (long long)i * mG] * z[k];
    zl[i] = r > 0.0 ? r : 0.0;
    zu[i] = r < 0.0 ? -r : 0.0;
  }
  return status;
}
#endif /* GPSAFE_CONIC_IPM_CORE */
