/* Stair: a counter that starts at 1 and steps by 1 at the time events t = 1, 2, 3, ...; x' = counter. */
#include <math.h>

#include "model.h"

enum { COUNTER, X, DER_X };
const unsigned N_VARS = 3, N_STATES = 1, N_INDICATORS = 0;
const unsigned STATE_VR[] = {X}, DER_VR[] = {DER_X};
const int DISCRETE_INPUT[] = {0, 0, 0};
const int SETTABLE[] = {0, 1, 0};

void model_start(Model *m) {
  m->v[COUNTER] = 1.0;
  m->v[X] = 0.0;
  m->next_event = 1.0;
  m->next_event_defined = 1;
}
void model_derivatives(Model *m) { m->v[DER_X] = m->v[COUNTER]; }
void model_indicators(Model *m, double *z) { (void)m, (void)z; }
void model_event(Model *m) {
  if (m->next_event_defined && m->time >= m->next_event) {
    m->v[COUNTER] += 1.0;
    m->next_event += 1.0;
  }
}
double model_fail_time(const Model *m) {
  (void)m;
  return INFINITY;
}
