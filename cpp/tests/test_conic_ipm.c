/* Unit tests of the plain-C conic solver (cpp/conic/conic_ipm.c), run by ctest.
 *
 * Every expected answer is a closed form (projections onto a half-line, a polygon edge, a disc; a
 * symmetric relaxation), not another run of the solver.  Also: a primal infeasible program gives
 * status 2, invalid data status 4 without touching memory outside the workspace (canaries after the
 * reported size), 1,000 rows solve as accurately as 10, and rows the box implies are screened with
 * multiplier 0 while the box multipliers stay right. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "conic_ipm.c"

static int failures = 0;

#define CHECK(cond, ...)                                     \
  do {                                                       \
    if (!(cond)) {                                           \
      ++failures;                                            \
      fprintf(stderr, "%s:%d: FAILED ", __FILE__, __LINE__); \
      fprintf(stderr, __VA_ARGS__);                          \
      fprintf(stderr, "\n");                                 \
    }                                                        \
  } while (0)

#define CANARY 8

typedef struct {
  double* w;
  gpsafe_ipm_int* iw;
  long long nw, niw;
} work;

static work make_work(const gpsafe_ipm_dims* D) {
  work W;
  gpsafe_ipm_work(D, &W.nw, &W.niw);
  W.w = malloc(sizeof(double) * (size_t)(W.nw + CANARY));
  W.iw = malloc(sizeof(gpsafe_ipm_int) * (size_t)(W.niw + CANARY));
  for (long long i = 0; i < W.nw + CANARY; ++i) W.w[i] = 12345.0;
  for (long long i = 0; i < W.niw + CANARY; ++i) W.iw[i] = 777;
  for (int i = 0; i < CANARY; ++i) {
    W.w[W.nw + i] = -9.25;
    W.iw[W.niw + i] = -31;
  }
  return W;
}

/* the canaries after the reported workspace are untouched; frees */
static void check_work(work* W, const char* what) {
  int ok = 1;
  for (int i = 0; i < CANARY; ++i) ok = ok && W->w[W->nw + i] == -9.25 && W->iw[W->niw + i] == -31;
  CHECK(ok, "%s: the solver wrote outside its workspace", what);
  free(W->w);
  free(W->iw);
}

static double rel_err(double a, double b) { return fabs(a - b) / fmax(1.0, fabs(b)); }

/* min (x - r)^2 s.t. x <= c_i (i < k; the tightest is c = 1): x = min(r, 1) */
static void test_half_line(int k, double r) {
  const int n = 1;
  double* G = calloc((size_t)k, sizeof(double));
  double* h = calloc((size_t)k, sizeof(double));
  for (int i = 0; i < k; ++i) {
    G[i] = 1.0;                           /* h - G x = c_i - x >= 0 */
    h[i] = 1.0 + (double)(i * 7 % k) / k; /* a permutation: the tight row is not the first */
  }
  const double P = 2.0, q = -2.0 * r, lb = -INFINITY, ub = INFINITY;
  gpsafe_ipm_dims D = {n, 0, k, 0, 0, 0, 50, 1e-13};
  work W = make_work(&D);
  double x, zl, zu, info[5];
  double* z = calloc((size_t)k, sizeof(double));
  gpsafe_ipm_solve(&D, &P, 0, &q, G, 0, h, &lb, &ub, &x, z, &zl, &zu, info, W.w, W.iw);
  CHECK(info[0] == 0, "half line k=%d: status %g", k, info[0]);
  CHECK(rel_err(x, fmin(r, 1.0)) < 1e-10, "half line k=%d r=%g: x=%.17g", k, r, x);
  /* the multiplier of the tight row: 2 (r - 1) when active, all others 0 */
  double zsum = 0.0;
  for (int i = 0; i < k; ++i) zsum += z[i];
  CHECK(rel_err(zsum, r > 1.0 ? 2.0 * (r - 1.0) : 0.0) < 1e-8, "half line k=%d: sum z=%.17g", k, zsum);
  check_work(&W, "half line");
  free(G);
  free(h);
  free(z);
}

/* min |u - r|^2 over u in R^2 with the box [-5, 5]^2 and k rows u_1 + u_2 <= 1 + i (all parallel,
 * the tightest i = 0): the projection of r = (3, 2) on the line u_1 + u_2 = 1 is (1, 0) */
static void test_polygon_edge(int k) {
  const int n = 2;
  double* G = calloc((size_t)k * 2, sizeof(double));
  double* h = calloc((size_t)k, sizeof(double));
  for (int i = 0; i < k; ++i) {
    G[i] = 1.0;     /* column 0 */
    G[k + i] = 1.0; /* column 1 */
    h[i] = 1.0 + (double)((i * 13) % k);
  }
  const double P[4] = {2.0, 0.0, 0.0, 2.0}, q[2] = {-6.0, -4.0}, lb[2] = {-5, -5}, ub[2] = {5, 5};
  gpsafe_ipm_dims D = {n, 0, k, 0, 0, 0, 50, 1e-13};
  work W = make_work(&D);
  double x[2], zl[2], zu[2], info[5];
  double* z = calloc((size_t)k, sizeof(double));
  gpsafe_ipm_solve(&D, P, 0, q, G, 0, h, lb, ub, x, z, zl, zu, info, W.w, W.iw);
  CHECK(info[0] == 0, "polygon k=%d: status %g", k, info[0]);
  CHECK(fabs(x[0] - 1.0) < 1e-9 && fabs(x[1]) < 1e-9, "polygon k=%d: x=(%.17g, %.17g)", k, x[0], x[1]);
  check_work(&W, "polygon");
  free(G);
  free(h);
  free(z);
}

/* rows implied by the box are screened out: min |u - r|^2, r = (10, 0), box [-1, 1]^2, rows
 * u_1 <= 5 + i.  u = (1, 0), the box multiplier zu_1 = 2 (10 - 1) = 18, every row's multiplier 0 */
static void test_implied_rows(int k) {
  double* G = calloc((size_t)k * 2, sizeof(double));
  double* h = calloc((size_t)k, sizeof(double));
  for (int i = 0; i < k; ++i) {
    G[i] = 1.0;
    h[i] = 5.0 + i;
  }
  const double P[4] = {2.0, 0.0, 0.0, 2.0}, q[2] = {-20.0, 0.0}, lb[2] = {-1, -1}, ub[2] = {1, 1};
  gpsafe_ipm_dims D = {2, 0, k, 0, 0, 0, 50, 1e-13};
  work W = make_work(&D);
  double x[2], zl[2], zu[2], info[5];
  double* z = calloc((size_t)k, sizeof(double));
  gpsafe_ipm_solve(&D, P, 0, q, G, 0, h, lb, ub, x, z, zl, zu, info, W.w, W.iw);
  CHECK(info[0] == 0, "implied rows k=%d: status %g", k, info[0]);
  CHECK(fabs(x[0] - 1.0) < 1e-9 && fabs(x[1]) < 1e-9, "implied rows: x=(%.17g, %.17g)", x[0], x[1]);
  CHECK(rel_err(zu[0], 18.0) < 1e-8 && fabs(zl[0]) < 1e-9 && fabs(zu[1]) < 1e-9 && fabs(zl[1]) < 1e-9,
        "implied rows: zl=(%g, %g) zu=(%g, %g)", zl[0], zl[1], zu[0], zu[1]);
  CHECK(gpsafe_ipm_amax(z, k) == 0.0, "implied rows: a row multiplier %g", gpsafe_ipm_amax(z, k));
  check_work(&W, "implied rows");
  free(G);
  free(h);
  free(z);
}

/* min |u - r|^2 s.t. |u| <= 1 (a cone of dimension 3: h = (1, 0, 0), G = (0; -I)): u = r / |r| */
static void test_disc(void) {
  const int n = 2;
  const double r[2] = {3.0, -4.0};
  const double P[4] = {2.0, 0.0, 0.0, 2.0}, q[2] = {-2.0 * r[0], -2.0 * r[1]};
  const double G[6] = {0.0, -1.0, 0.0, 0.0, 0.0, -1.0}; /* column-major 3 x 2 */
  const double h[3] = {1.0, 0.0, 0.0}, lb[2] = {-INFINITY, -INFINITY}, ub[2] = {INFINITY, INFINITY};
  const int cones[1] = {3};
  gpsafe_ipm_dims D = {n, 0, 0, 1, cones, 0, 50, 1e-13};
  work W = make_work(&D);
  double x[2], z[3], zl[2], zu[2], info[5];
  gpsafe_ipm_solve(&D, P, 0, q, G, 0, h, lb, ub, x, z, zl, zu, info, W.w, W.iw);
  CHECK(info[0] == 0, "disc: status %g", info[0]);
  CHECK(fabs(x[0] - 0.6) < 1e-9 && fabs(x[1] + 0.8) < 1e-9, "disc: x=(%.17g, %.17g)", x[0], x[1]);
  check_work(&W, "disc");
}

/* x <= -1 and x >= 1 relaxed by separable amounts e_1, e_2 >= 0 with cost rho (e + e^2/2):
 * min x^2 + rho sum (e_i + e_i^2 / 2) s.t. -1 - x + e_1 >= 0, -1 + x + e_2 >= 0.  By symmetry x = 0
 * and e_1 = e_2 = 1 (for rho > 0 the constraints bind: the cost of e is increasing). */
static void test_separable_relaxation(double rho) {
  const int n = 3, ns = 2;
  const double P = 2.0, ps[2] = {rho, rho}, q[3] = {0.0, rho, rho};
  const double G[2] = {1.0, -1.0}; /* the dense column (x): h - G x - e... written h - [G g] [x; e] */
  const double gs[2] = {-1.0, -1.0};
  const double h[2] = {-1.0, -1.0};
  const double lb[3] = {-INFINITY, 0.0, 0.0}, ub[3] = {INFINITY, INFINITY, INFINITY};
  const int srow[2] = {0, 1};
  gpsafe_ipm_dims D = {n, ns, 2, 0, 0, srow, 50, 1e-13};
  work W = make_work(&D);
  double x[3], z[2], zl[3], zu[3], info[5];
  gpsafe_ipm_solve(&D, &P, ps, q, G, gs, h, lb, ub, x, z, zl, zu, info, W.w, W.iw);
  CHECK(info[0] == 0, "relaxation rho=%g: status %g", rho, info[0]);
  CHECK(fabs(x[0]) < 1e-9 && rel_err(x[1], 1.0) < 1e-9 && rel_err(x[2], 1.0) < 1e-9,
        "relaxation rho=%g: x=(%.17g, %.17g, %.17g)", rho, x[0], x[1], x[2]);
  /* stationarity in e: rho (1 + e) = z -> z = 2 rho */
  CHECK(rel_err(z[0], 2.0 * rho) < 1e-8 && rel_err(z[1], 2.0 * rho) < 1e-8, "relaxation: z=(%g, %g)", z[0], z[1]);
  check_work(&W, "relaxation");
}

/* the same two rows hard: no x satisfies both -> status 2 (a certificate), never "converged" */
static void test_infeasible(void) {
  const double P = 2.0, q = 0.0, G[2] = {1.0, -1.0}, h[2] = {-1.0, -1.0}, lb = -10.0, ub = 10.0;
  gpsafe_ipm_dims D = {1, 0, 2, 0, 0, 0, 50, 1e-13};
  work W = make_work(&D);
  double x, z[2], zl, zu, info[5];
  gpsafe_ipm_solve(&D, &P, 0, &q, G, 0, h, &lb, &ub, &x, z, &zl, &zu, info, W.w, W.iw);
  CHECK(info[0] == 2, "infeasible: status %g", info[0]);
  check_work(&W, "infeasible");
}

/* NaN data, a separable row out of range, two separable variables in one cone: status 4 */
static void test_invalid(void) {
  double P = 2.0, q = 0.0, G[2] = {1.0, -1.0}, h[2] = {1.0, 1.0}, lb = -1.0, ub = 1.0;
  gpsafe_ipm_dims D = {1, 0, 2, 0, 0, 0, 50, 1e-13};
  double x, z[2], zl, zu, info[5];
  work W = make_work(&D);
  h[1] = NAN;
  gpsafe_ipm_solve(&D, &P, 0, &q, G, 0, h, &lb, &ub, &x, z, &zl, &zu, info, W.w, W.iw);
  CHECK(info[0] == 4 && isnan(x), "NaN h: status %g, x %g", info[0], x);
  h[1] = 1.0;
  q = INFINITY;
  gpsafe_ipm_solve(&D, &P, 0, &q, G, 0, h, &lb, &ub, &x, z, &zl, &zu, info, W.w, W.iw);
  CHECK(info[0] == 4, "inf q: status %g", info[0]);
  check_work(&W, "invalid");

  const double P2 = 2.0, ps[2] = {1.0, 1.0}, q3[3] = {0, 0, 0}, G3[3] = {0, 0, 0}, gs[2] = {-1, -1};
  const double h3[3] = {1, 0, 0}, lb3[3] = {-1, 0, 0}, ub3[3] = {1, INFINITY, INFINITY};
  const int cones[1] = {3};
  const int srow_bad[2] = {0, 5}, srow_same_cone[2] = {0, 1};
  double x3[3], z3[3], zl3[3], zu3[3];
  gpsafe_ipm_dims D3 = {3, 2, 0, 1, cones, srow_bad, 50, 1e-13};
  work W3 = make_work(&D3);
  gpsafe_ipm_solve(&D3, &P2, ps, q3, G3, gs, h3, lb3, ub3, x3, z3, zl3, zu3, info, W3.w, W3.iw);
  CHECK(info[0] == 4, "separable row out of range: status %g", info[0]);
  D3.srow = srow_same_cone;
  gpsafe_ipm_solve(&D3, &P2, ps, q3, G3, gs, h3, lb3, ub3, x3, z3, zl3, zu3, info, W3.w, W3.iw);
  CHECK(info[0] == 4, "two separable variables in one cone: status %g", info[0]);
  check_work(&W3, "invalid separable");
}

/* a vertex with a small box multiplier (issue 26: the closed-loop step where the Python loop and the
 * C++ episode parted): min 1/2 p |u|^2 + q'u, box [-1, 1]^2, one row g'u <= h.  The answer is the
 * vertex u = (1, (g_0 - h) / -g_1) with the box multiplier ~5e-5.  The Newton matrix becomes
 * singular in floating point (the row's z/s ~ 1e17 beside the box row's ~0.3) before the box row's
 * z exceeds its s; most data a few ulps apart ended in an unpolished iterate off the vertex by
 * ~2e-4.  Every perturbation must land on the vertex. */
static void test_small_multiplier_vertex(void) {
  const double d0[9] = {0.07558893450700423,
                        0.0,
                        0.0,
                        0.07558893450700423,
                        -1.0,
                        0.8719349241037202,
                        0.4808781225017468,
                        -0.4898496139020459,
                        0.02927226359620726};
  const double lb[2] = {-1.0, -1.0}, ub[2] = {1.0, 1.0};
  gpsafe_ipm_dims D = {2, 0, 1, 0, 0, 0, 50, 1e-13};
  work W = make_work(&D);
  int off = 0;
  unsigned state = 12345u;
  for (int trial = 0; trial < 500; ++trial) {
    double d[9];
    for (int i = 0; i < 9; ++i) {
      state = state * 1103515245u + 12345u; /* a few ulps: |relative| <= 4e-16 */
      const double r = trial ? ((double)(state >> 8) / 16777216.0 - 0.5) * 8e-16 : 0.0;
      d[i] = d0[i] * (1.0 + r);
    }
    double x[2], z[1], zl[2], zu[2], info[5];
    gpsafe_ipm_solve(&D, d, 0, d + 4, d + 6, 0, d + 8, lb, ub, x, z, zl, zu, info, W.w, W.iw);
    const double x1 = (d[6] - d[8]) / -d[7];
    off += !(fabs(x[0] - 1.0) <= 1e-12 && fabs(x[1] - x1) <= 1e-12);
  }
  CHECK(off == 0, "small-multiplier vertex: %d of 500 perturbations off the vertex", off);
  check_work(&W, "small-multiplier vertex");
}

int main(void) {
  test_half_line(1, 3.0);
  test_half_line(10, 3.0);
  test_half_line(1000, 3.0);
  test_half_line(1000, 0.25); /* inactive everywhere */
  test_polygon_edge(10);
  test_polygon_edge(2000);
  test_implied_rows(1);
  test_implied_rows(500);
  test_disc();
  test_separable_relaxation(1.0);
  test_separable_relaxation(1e3);
  test_infeasible();
  test_invalid();
  test_small_multiplier_vertex();
  if (failures) {
    fprintf(stderr, "%d check(s) failed\n", failures);
    return 1;
  }
  printf("conic_ipm: all checks passed\n");
  return 0;
}
