/* Counter: like the reference FMU Stair, a counter that starts at 1 and steps by 1 at the time events
 * t = 1, 2, 3, ... and NO continuous state (N_STATES = 0): an importer must not ask for states. */
#include <math.h>

#include "model.h"

enum { COUNTER };
const unsigned N_VARS = 1, N_STATES = 0, N_INDICATORS = 0;
const unsigned STATE_VR[1] = {0}, DER_VR[1] = {0}; /* unused: no states */
const int DISCRETE_INPUT[] = {0};
const int SETTABLE[] = {0};

void model_start(Model *m) {
  m->v[COUNTER] = 1.0;
  m->next_event = 1.0;
  m->next_event_defined = 1;
}
void model_derivatives(Model *m) { (void)m; }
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
