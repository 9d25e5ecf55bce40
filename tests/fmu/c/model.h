/* Tiny test models behind one interface, wrapped as FMI 2.0 (fmi2_glue.c) and FMI 3.0 (fmi3_glue.c).
 * All variables are Real/Float64, indexed by value reference 0..N_VARS-1. */
#ifndef GPSAFE_TEST_MODEL_H
#define GPSAFE_TEST_MODEL_H

#include <stddef.h>

#define MAX_VARS 16

typedef struct {
  double time;
  double v[MAX_VARS];
  double next_event; /* next time event, valid when next_event_defined */
  int next_event_defined;
} Model;

extern const unsigned N_VARS, N_STATES, N_INDICATORS;
extern const unsigned STATE_VR[], DER_VR[];
extern const int DISCRETE_INPUT[]; /* per vr: settable only in Event/Initialization Mode */
extern const int SETTABLE[];       /* per vr: parameter, input or state with a start value */

void model_start(Model *m);
void model_derivatives(Model *m);           /* writes v[DER_VR[i]] */
void model_indicators(Model *m, double *z); /* N_INDICATORS values */
void model_event(Model *m);                 /* discrete update at an event */
double model_fail_time(const Model *m);     /* CS: doStep past this time is discarded */

/* Co-Simulation by fixed-step RK4 (internal step <= CS_H) with time events hit exactly and state
 * events handled at the end of the internal step where the indicator changed sign; returns 0, or 1
 * if the step is discarded (past model_fail_time). Shared by both glues: FMI 2.0 and 3.0 agree. */
int core_do_step(Model *m, double t, double h);

/* Value access shared by both glues; each returns NULL or the error message to log. */
const char *core_get(Model *m, const unsigned vr[], size_t n, double v[]);
const char *core_set(Model *m, int continuous_time_mode, const unsigned vr[], size_t n, const double v[]);
const char *core_states(Model *m, double x[], size_t nx, int set); /* get, or set when set != 0 */
const char *core_derivatives(Model *m, double dx[], size_t nx);
const char *core_indicators(Model *m, double z[], size_t nz);

#endif
