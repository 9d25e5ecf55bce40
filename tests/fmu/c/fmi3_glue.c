/* FMI 3.0 ME + CS wrapper of a model.h model: the same model and Co-Simulation stepping as
 * fmi2_glue.c, so an FMI 3.0 FMU and its FMI 2.0 twin give the same answers.  The independent
 * variable time has value reference TIME_VR.  Unused functions are in fmi_stubs.c. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_config.h" /* MODEL_GUID, FMI_VERSION: written by the test that builds the FMU */
#include "model.h"

#define TIME_VR 1000

enum Mode { INSTANTIATED, INIT, EVENT, CONTINUOUS, STEP, TERMINATED };

typedef struct {
  Model m;
  enum Mode mode;
  int me;
  fmi3InstanceEnvironment env;
  fmi3LogMessageCallback log;
} Inst;

static fmi3Status fail(Inst *c, fmi3Status status, const char *msg) {
  if (c && c->log) c->log(c->env, status, "logError", msg);
  return status;
}

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
  (void)c, (void)on, (void)n, (void)cat;
  return fmi3OK;
}

static fmi3Instance instantiate(fmi3String token, int me, fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
  if (!token || strcmp(token, MODEL_GUID) != 0) {
    if (log) log(env, fmi3Error, "logError", "wrong instantiationToken");
    return NULL;
  }
  Inst *c = calloc(1, sizeof(Inst));
  if (!c) return NULL;
  c->me = me;
  c->env = env;
  c->log = log;
  model_start(&c->m);
  c->mode = INSTANTIATED;
  return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
  (void)name, (void)res, (void)visible, (void)logging;
  return instantiate(token, 1, env, log);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventMode, fmi3Boolean early,
                                         const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback upd) {
  (void)name, (void)res, (void)visible, (void)logging, (void)eventMode, (void)early, (void)req, (void)nreq, (void)upd;
  return instantiate(token, 0, env, log);
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
  (void)tolDef, (void)tol, (void)stopDef, (void)stop;
  Inst *s = c;
  s->m.time = t0;
  s->mode = INIT;
  return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
  Inst *s = c;
  s->mode = s->me ? EVENT : STEP;
  model_derivatives(&s->m);
  return fmi3OK;
}
fmi3Status fmi3EnterEventMode(fmi3Instance c) {
  ((Inst *)c)->mode = EVENT;
  return fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) {
  ((Inst *)c)->mode = TERMINATED;
  return fmi3OK;
}
fmi3Status fmi3Reset(fmi3Instance c) {
  Inst *s = c;
  memset(&s->m, 0, sizeof s->m);
  model_start(&s->m);
  s->mode = INSTANTIATED;
  return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
  Inst *s = c;
  if (nv != n) return fail(s, fmi3Error, "fmi3GetFloat64: arrays are not supported");
  model_derivatives(&s->m);
  for (size_t i = 0; i < n; i++) {
    if (vr[i] == TIME_VR) {
      v[i] = s->m.time;
      continue;
    }
    if (vr[i] >= N_VARS) return fail(s, fmi3Error, "fmi3GetFloat64: unknown value reference");
    v[i] = s->m.v[vr[i]];
  }
  return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
  Inst *s = c;
  if (nv != n) return fail(s, fmi3Error, "fmi3SetFloat64: arrays are not supported");
  for (size_t i = 0; i < n; i++) {
    if (vr[i] >= N_VARS || !SETTABLE[vr[i]]) return fail(s, fmi3Error, "fmi3SetFloat64: variable is not settable");
    if (DISCRETE_INPUT[vr[i]] && s->mode == CONTINUOUS)
      return fail(s, fmi3Error, "fmi3SetFloat64: a discrete input cannot be set in Continuous-Time Mode");
    s->m.v[vr[i]] = v[i];
  }
  return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *need, fmi3Boolean *terminate, fmi3Boolean *nominals,
                                    fmi3Boolean *values, fmi3Boolean *defined, fmi3Float64 *next) {
  Inst *s = c;
  model_event(&s->m);
  *need = fmi3False;
  *terminate = fmi3False;
  *nominals = fmi3False;
  *values = fmi3True;
  *defined = s->m.next_event_defined ? fmi3True : fmi3False;
  *next = s->m.next_event;
  return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
  ((Inst *)c)->mode = CONTINUOUS;
  return fmi3OK;
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noPrior, fmi3Boolean *enter,
                                       fmi3Boolean *terminate) {
  (void)c, (void)noPrior;
  *enter = fmi3False;
  *terminate = fmi3False;
  return fmi3OK;
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
  ((Inst *)c)->m.time = t;
  return fmi3OK;
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
  Inst *s = c;
  if (nx != N_STATES) return fail(s, fmi3Error, "wrong number of states");
  for (size_t i = 0; i < nx; i++) s->m.v[STATE_VR[i]] = x[i];
  return fmi3OK;
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
  Inst *s = c;
  if (nx != N_STATES) return fail(s, fmi3Error, "wrong number of states");
  model_derivatives(&s->m);
  for (size_t i = 0; i < nx; i++) dx[i] = s->m.v[DER_VR[i]];
  return fmi3OK;
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
  Inst *s = c;
  if (nz != N_INDICATORS) return fail(s, fmi3Error, "wrong number of event indicators");
  model_indicators(&s->m, z);
  return fmi3OK;
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
  Inst *s = c;
  if (nx != N_STATES) return fail(s, fmi3Error, "wrong number of states");
  for (size_t i = 0; i < nx; i++) x[i] = s->m.v[STATE_VR[i]];
  return fmi3OK;
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
  (void)c;
  for (size_t i = 0; i < nx; i++) x[i] = 1.0;
  return fmi3OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
  (void)c;
  *n = N_INDICATORS;
  return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
  (void)c;
  *n = N_STATES;
  return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noPrior, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
  (void)noPrior;
  Inst *s = c;
  *event = fmi3False;
  *terminate = fmi3False;
  *early = fmi3False;
  *last = t;
  if (core_do_step(&s->m, t, h)) return fail(s, fmi3Discard, "doStep past t_fail: discarded");
  *last = t + h;
  return fmi3OK;
}
