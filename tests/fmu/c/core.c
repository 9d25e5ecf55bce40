#include <math.h>
#include <string.h>

#include "model.h"

#define CS_H 1e-4

static void rk4(Model *m, double h) {
  double x0[MAX_VARS], k[4][MAX_VARS];
  const double c[4] = {0.0, 0.5, 0.5, 1.0};
  const double t0 = m->time;
  for (unsigned i = 0; i < N_STATES; i++) x0[i] = m->v[STATE_VR[i]];
  for (int s = 0; s < 4; s++) {
    for (unsigned i = 0; i < N_STATES; i++) m->v[STATE_VR[i]] = x0[i] + (s ? c[s] * h * k[s - 1][i] : 0.0);
    m->time = t0 + c[s] * h;
    model_derivatives(m);
    for (unsigned i = 0; i < N_STATES; i++) k[s][i] = m->v[DER_VR[i]];
  }
  for (unsigned i = 0; i < N_STATES; i++)
    m->v[STATE_VR[i]] = x0[i] + h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
  m->time = t0 + h;
}

int core_do_step(Model *m, double t, double h) {
  const double t_end = t + h;
  double z0[MAX_VARS], z1[MAX_VARS];
  if (t_end > model_fail_time(m)) return 1;
  m->time = t;
  for (long n = 0; m->time < t_end && n < 100000000L; n++) {
    if (m->next_event_defined && m->time >= m->next_event) {
      model_event(m);
      continue;
    }
    double stop = t_end;
    if (m->next_event_defined && m->next_event < stop) stop = m->next_event;
    const double step = stop - m->time < CS_H ? stop - m->time : CS_H;
    model_indicators(m, z0);
    rk4(m, step);
    if (stop - m->time < 1e-14 * (1.0 + fabs(stop))) m->time = stop;
    model_indicators(m, z1);
    int state_event = 0;
    for (unsigned i = 0; i < N_INDICATORS; i++) state_event |= (z0[i] > 0) != (z1[i] > 0);
    if (state_event) model_event(m);
  }
  m->time = t_end;
  if (m->next_event_defined && m->time >= m->next_event) model_event(m);
  model_derivatives(m);
  return 0;
}
