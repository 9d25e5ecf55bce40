/* A discrete Real input u (settable only in Event Mode) integrated: x' = u.  Co-Simulation discards
 * any doStep that ends after the parameter t_fail. */
#include "model.h"

enum { U, X, DER_X, T_FAIL };
const unsigned N_VARS = 4, N_STATES = 1, N_INDICATORS = 0;
const unsigned STATE_VR[] = {X}, DER_VR[] = {DER_X};
const int DISCRETE_INPUT[] = {1, 0, 0, 0};
const int SETTABLE[] = {1, 1, 0, 1};

void model_start(Model *m) {
  m->v[U] = 0.0;
  m->v[X] = 0.0;
  m->v[T_FAIL] = 1e30;
  m->next_event_defined = 0;
}
void model_derivatives(Model *m) { m->v[DER_X] = m->v[U]; }
void model_indicators(Model *m, double *z) { (void)m, (void)z; }
void model_event(Model *m) { (void)m; }
double model_fail_time(const Model *m) { return m->v[T_FAIL]; }
