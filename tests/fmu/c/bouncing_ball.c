/* Bouncing ball: h' = v, v' = -g; at h <= 0 with v < 0: h = 0, v = -e v (event indicator z = h). */
#include <math.h>

#include "model.h"

enum { H, DER_H, V, DER_V, G, E };
const unsigned N_VARS = 6, N_STATES = 2, N_INDICATORS = 1;
const unsigned STATE_VR[] = {H, V}, DER_VR[] = {DER_H, DER_V};
const int DISCRETE_INPUT[] = {0, 0, 0, 0, 0, 0};
const int SETTABLE[] = {1, 0, 1, 0, 1, 1};

void model_start(Model *m) {
  m->v[H] = 1.0;
  m->v[V] = 0.0;
  m->v[G] = 9.81;
  m->v[E] = 0.7;
  m->next_event_defined = 0;
}
void model_derivatives(Model *m) {
  m->v[DER_H] = m->v[V];
  m->v[DER_V] = -m->v[G];
}
void model_indicators(Model *m, double *z) { z[0] = m->v[H]; }
void model_event(Model *m) {
  if (m->v[H] <= 0 && m->v[V] < 0) {
    m->v[H] = 0.0;
    m->v[V] = -m->v[E] * m->v[V];
  }
}
double model_fail_time(const Model *m) {
  (void)m;
  return INFINITY;
}
