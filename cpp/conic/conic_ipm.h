/* gpsafe conic interior-point solver: the interface (the implementation is conic_ipm.c).
 *
 *   minimise  1/2 x'Px + q'x   subject to   h - Gx in K,   lb <= x <= ub
 *
 * K = R+^nl x Q^{q_1} x ... x Q^{q_nq} (second-order cones, first entry the "t" part).
 *
 * Variables come in two kinds: the first n - ns are *dense* (inputs, CLF slacks: a dense block P_dd
 * of the cost and dense columns of G), the last ns are *separable*: each has a diagonal cost entry
 * ps_j and exactly one entry gs_j in G, at row srow[j] (the relaxation amount of one barrier row,
 * say), and no block of G (a linear row or a cone) holds two of them.  The Newton systems then
 * reduce to a dense (n - ns) x (n - ns) Schur complement plus diagonals: O(rows * nd^2) per
 * iteration for any number of rows.  ns = 0 is the plain dense solver.
 *
 * No allocation: the caller passes a workspace of gpsafe_ipm_work() doubles and integers.  Every
 * loop is bounded by the dimensions and max_iter; the solver is re-entrant (no static state).
 *
 * Data (matrices column-major): P (nd x nd), ps (ns), q (n), G (mG x nd, the dense columns),
 * gs (ns), h (mG), lb, ub (n; +-inf allowed; a separable variable must not be pinned, lb < ub).
 * mG = nl + q_1 + ... + q_nq.  Out: x (n), z (mG), zl, zu (n), info (5) =
 * [status, iterations, primal residual, dual residual, duality gap].
 * Status: 0 converged, 1 iteration limit, 2 primal infeasible (certificate found),
 * 3 numerical failure (non-finite iterate, factorisation failed), 4 invalid input or workspace.
 */
#ifndef GPSAFE_CONIC_IPM_H
#define GPSAFE_CONIC_IPM_H

#ifndef casadi_int
#define casadi_int long long int
#endif
typedef casadi_int gpsafe_ipm_int; /* the integer workspace (CasADi's iw) */

#define GPSAFE_IPM_DMAX 64 /* dense variables (the O(nd^3) part; rows and separable ones unlimited) */
#define GPSAFE_IPM_PMAX 40 /* largest polishing system (variables + active multipliers) */

typedef struct {
  int n;           /* variables (dense ones first) */
  int ns;          /* separable variables (the last ns) */
  int nl;          /* linear rows of G (the first nl rows) */
  int nq;          /* second-order cones (after the linear rows) */
  const int* q;    /* their dimensions (nq entries, each >= 1) */
  const int* srow; /* ns entries: the row of G holding separable variable j */
  int max_iter;    /* iteration limit */
  double tol;      /* relative stopping tolerance */
} gpsafe_ipm_dims;

/* workspace sizes (doubles, integers) the solve needs for these dimensions */
static void gpsafe_ipm_work(const gpsafe_ipm_dims* D, long long* n_w, long long* n_iw);

/* solve; returns info[0].  w, iw: workspaces of at least gpsafe_ipm_work() entries. */
static int gpsafe_ipm_solve(const gpsafe_ipm_dims* D, const double* P, const double* ps, const double* q,
                            const double* G, const double* gs, const double* h, const double* lb, const double* ub,
                            double* x, double* z, double* zl, double* zu, double* info, double* w, gpsafe_ipm_int* iw);

#endif /* GPSAFE_CONIC_IPM_H */
