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

const char *core_get(Model *m, const unsigned vr[], size_t n, double v[]) {
  model_derivatives(m);
  for (size_t i = 0; i < n; i++) {
    if (vr[i] >= N_VARS) return "unknown value reference";
    v[i] = m->v[vr[i]];
  }
  return NULL;
}

const char *core_set(Model *m, int continuous_time_mode, const unsigned vr[], size_t n, const double v[]) {
  for (size_t i = 0; i < n; i++) {
    if (vr[i] >= N_VARS || !SETTABLE[vr[i]]) return "variable is not settable";
    if (DISCRETE_INPUT[vr[i]] && continuous_time_mode) return "a discrete input cannot be set in Continuous-Time Mode";
    m->v[vr[i]] = v[i];
  }
  return NULL;
}

const char *core_states(Model *m, double x[], size_t nx, int set) {
  /* as the reference FMUs (Stair, Feedthrough): a model without states refuses the call */
  if (N_STATES == 0) return "the model has no continuous states";
  if (nx != N_STATES) return "wrong number of states";
  for (size_t i = 0; i < nx; i++) {
    if (set)
      m->v[STATE_VR[i]] = x[i];
    else
      x[i] = m->v[STATE_VR[i]];
  }
  return NULL;
}

const char *core_derivatives(Model *m, double dx[], size_t nx) {
  if (N_STATES == 0) return "the model has no continuous states";
  if (nx != N_STATES) return "wrong number of states";
  model_derivatives(m);
  for (size_t i = 0; i < nx; i++) dx[i] = m->v[DER_VR[i]];
  return NULL;
}

const char *core_indicators(Model *m, double z[], size_t nz) {
  if (nz != N_INDICATORS) return "wrong number of event indicators";
  model_indicators(m, z);
  return NULL;
}
