/* FMI 2.0 ME + CS wrapper of a model.h model (the functions FMUPlant calls; the rest in fmi_stubs.c).
 * Built by tests/fmu/conftest.py (test_fmu): cc -shared -fPIC -I<fmpy c-code> fmi2_glue.c core.c <model>.c */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_config.h" /* MODEL_GUID, FMI_VERSION: written by the test that builds the FMU */
#include "model.h"

enum Mode { INSTANTIATED, INIT, EVENT, CONTINUOUS, STEP, TERMINATED };

typedef struct {
  Model m;
  enum Mode mode;
  fmi2Type type;
  fmi2CallbackFunctions cb;
  char name[64];
} Inst;

static fmi2Status fail(Inst *c, fmi2Status status, const char *msg) {
  if (c && c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, status, "logError", msg);
  return status;
}

static fmi2Status check(Inst *c, const char *err) { return err ? fail(c, fmi2Error, err) : fmi2OK; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
  (void)c, (void)on, (void)n, (void)cat;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
  (void)res, (void)visible, (void)logging;
  if (!guid || strcmp(guid, MODEL_GUID) != 0) {
    if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logError", "wrong GUID %s", guid);
    return NULL;
  }
  Inst *c = calloc(1, sizeof(Inst));
  if (!c) return NULL;
  c->cb = *cb;
  c->type = type;
  strncpy(c->name, name ? name : "", sizeof c->name - 1);
  model_start(&c->m);
  c->mode = INSTANTIATED;
  return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef,
                               fmi2Real stop) {
  (void)tolDef, (void)tol, (void)stopDef, (void)stop;
  ((Inst *)c)->m.time = t0;
  return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  ((Inst *)c)->mode = INIT;
  return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  Inst *s = c;
  s->mode = s->type == fmi2ModelExchange ? EVENT : STEP;
  model_derivatives(&s->m);
  return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) {
  ((Inst *)c)->mode = TERMINATED;
  return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) {
  Inst *s = c;
  memset(&s->m, 0, sizeof s->m);
  model_start(&s->m);
  s->mode = INSTANTIATED;
  return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
  return check(c, core_get(&((Inst *)c)->m, vr, n, v));
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
  Inst *s = c;
  return check(s, core_set(&s->m, s->mode == CONTINUOUS, vr, n, v));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no Integer variables") : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no Integer variables") : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no Boolean variables") : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no Boolean variables") : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no String variables") : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
  (void)vr, (void)v;
  return n ? fail(c, fmi2Error, "no String variables") : fmi2OK;
}

/* Model Exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
  ((Inst *)c)->mode = EVENT;
  return fmi2OK;
}
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
  Inst *s = c;
  model_event(&s->m);
  info->newDiscreteStatesNeeded = fmi2False;
  info->terminateSimulation = fmi2False;
  info->nominalsOfContinuousStatesChanged = fmi2False;
  info->valuesOfContinuousStatesChanged = fmi2True;
  info->nextEventTimeDefined = s->m.next_event_defined ? fmi2True : fmi2False;
  info->nextEventTime = s->m.next_event;
  return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
  ((Inst *)c)->mode = CONTINUOUS;
  return fmi2OK;
}
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noPrior, fmi2Boolean *enter,
                                       fmi2Boolean *terminate) {
  (void)c, (void)noPrior;
  *enter = fmi2False;
  *terminate = fmi2False;
  return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
  ((Inst *)c)->m.time = t;
  return fmi2OK;
}
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
  return check(c, core_states(&((Inst *)c)->m, (fmi2Real *)x, nx, 1));
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
  return check(c, core_derivatives(&((Inst *)c)->m, dx, nx));
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
  return check(c, core_indicators(&((Inst *)c)->m, z, nz));
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  return check(c, core_states(&((Inst *)c)->m, x, nx, 0));
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  (void)c;
  for (size_t i = 0; i < nx; i++) x[i] = 1.0;
  return fmi2OK;
}

/* Co-Simulation */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
  (void)noPrior;
  Inst *s = c;
  if (core_do_step(&s->m, t, h)) return fail(s, fmi2Discard, "doStep past t_fail: discarded");
  return fmi2OK;
}
