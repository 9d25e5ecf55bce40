/* A damped oscillator xdot = [x2; -p0 x1 - p1 x2 + u] in CasADi's generated-code calling
 * convention, written by hand so the C++ tests need no Python. Functions: osc_rhs, osc_jac. */
typedef long long casadi_int;

static const casadi_int vec2[] = {2, 1, 1};                /* dense, compact form */
static const casadi_int vec1[] = {1, 1, 0, 1, 0};          /* dense, written out in full */
static const casadi_int mat2[] = {2, 2, 0, 1, 3, 1, 0, 1}; /* sparse: J = [0 1; -p0 -p1], (0,0) absent */

int osc_rhs(const double** arg, double** res, casadi_int* iw, double* w, int mem) {
  (void)iw, (void)w, (void)mem;
  const double *x = arg[0], *u = arg[1], *p = arg[2];
  res[0][0] = x[1];
  res[0][1] = -p[0] * x[0] - p[1] * x[1] + u[0];
  return 0;
}
casadi_int osc_rhs_n_in(void) { return 3; }
casadi_int osc_rhs_n_out(void) { return 1; }
const casadi_int* osc_rhs_sparsity_in(casadi_int i) { return i == 0 ? vec2 : i == 1 ? vec1 : vec2; }
const casadi_int* osc_rhs_sparsity_out(casadi_int i) {
  (void)i;
  return vec2;
}
int osc_rhs_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 3, *sz_res = 1, *sz_iw = 0, *sz_w = 0;
  return 0;
}

int osc_jac(const double** arg, double** res, casadi_int* iw, double* w, int mem) {
  (void)iw, (void)w, (void)mem;
  const double* p = arg[2];
  res[0][0] = -p[0]; /* column 0: row 1 */
  res[0][1] = 1.0;   /* column 1: row 0 */
  res[0][2] = -p[1]; /* column 1: row 1 */
  return 0;
}
casadi_int osc_jac_n_in(void) { return 3; }
casadi_int osc_jac_n_out(void) { return 1; }
const casadi_int* osc_jac_sparsity_in(casadi_int i) { return i == 0 ? vec2 : i == 1 ? vec1 : vec2; }
const casadi_int* osc_jac_sparsity_out(casadi_int i) {
  (void)i;
  return mat2;
}
int osc_jac_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 3, *sz_res = 1, *sz_iw = 0, *sz_w = 0;
  return 0;
}

/* For the shape checks of run_episode: a policy (x[2], t, g[0]) -> (u = -x1, d = t) and a
 * "fault" with two outputs (t, u) -> (u, u), which the episode must refuse. */
static const casadi_int empty[] = {0, 1, 1};
int osc_policy(const double** arg, double** res, casadi_int* iw, double* w, int mem) {
  (void)iw, (void)w, (void)mem;
  if (res[0]) res[0][0] = -arg[0][0];
  if (res[1]) res[1][0] = arg[1][0];
  return 0;
}
casadi_int osc_policy_n_in(void) { return 3; }
casadi_int osc_policy_n_out(void) { return 2; }
const casadi_int* osc_policy_sparsity_in(casadi_int i) { return i == 0 ? vec2 : i == 1 ? vec1 : empty; }
const casadi_int* osc_policy_sparsity_out(casadi_int i) {
  (void)i;
  return vec1;
}
int osc_policy_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 3, *sz_res = 2, *sz_iw = 0, *sz_w = 0;
  return 0;
}

int osc_fault2(const double** arg, double** res, casadi_int* iw, double* w, int mem) {
  (void)iw, (void)w, (void)mem;
  res[0][0] = arg[1][0];
  res[1][0] = arg[1][0];
  return 0;
}
casadi_int osc_fault2_n_in(void) { return 2; }
casadi_int osc_fault2_n_out(void) { return 2; }
const casadi_int* osc_fault2_sparsity_in(casadi_int i) {
  (void)i;
  return vec1;
}
const casadi_int* osc_fault2_sparsity_out(casadi_int i) {
  (void)i;
  return vec1;
}
int osc_fault2_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 2, *sz_res = 2, *sz_iw = 0, *sz_w = 0;
  return 0;
}

/* A malformed pattern (row index 5 in a 2 x 1 output): loading must refuse it. */
static const casadi_int bad_pattern[] = {2, 1, 0, 1, 5};
int osc_bad(const double** arg, double** res, casadi_int* iw, double* w, int mem) {
  (void)arg, (void)res, (void)iw, (void)w, (void)mem;
  return 0;
}
casadi_int osc_bad_n_in(void) { return 1; }
casadi_int osc_bad_n_out(void) { return 1; }
const casadi_int* osc_bad_sparsity_in(casadi_int i) {
  (void)i;
  return vec1;
}
const casadi_int* osc_bad_sparsity_out(casadi_int i) {
  (void)i;
  return bad_pattern;
}
int osc_bad_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 1, *sz_res = 1, *sz_iw = 0, *sz_w = 0;
  return 0;
}
