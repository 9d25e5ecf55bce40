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

static fmi3Status check(Inst *c, const char *err) { return err ? fail(c, fmi3Error, err) : fmi3OK; }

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
  if (n == 1 && vr[0] == TIME_VR) {
    v[0] = s->m.time;
    return fmi3OK;
  }
  return check(s, core_get(&s->m, vr, n, v));
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
  Inst *s = c;
  if (nv != n) return fail(s, fmi3Error, "fmi3SetFloat64: arrays are not supported");
  return check(s, core_set(&s->m, s->mode == CONTINUOUS, vr, n, v));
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
  return check(c, core_states(&((Inst *)c)->m, (fmi3Float64 *)x, nx, 1));
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
  return check(c, core_derivatives(&((Inst *)c)->m, dx, nx));
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
  return check(c, core_indicators(&((Inst *)c)->m, z, nz));
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
  return check(c, core_states(&((Inst *)c)->m, x, nx, 0));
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
