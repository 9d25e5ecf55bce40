/*
 * gpsafe FMI 2.0 runtime, the part every gpsafe FMU shares (the plant wrapper fmi2_wrapper.c and the
 * controller wrapper fmi2_controller.c): the instance state machine, logging, the FMI calls that do not
 * depend on the model, and the checks of fmi2Instantiate.  Each wrapper's instance struct starts with an
 * FmuBase, so an instance pointer is an FmuBase pointer.
 */
#ifndef GPSAFE_FMI2_COMMON_H
#define GPSAFE_FMI2_COMMON_H
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

typedef enum {
  ST_INSTANTIATED = 1 << 0,
  ST_INIT = 1 << 1,
  ST_EVENT = 1 << 2,
  ST_CONT = 1 << 3,
  ST_STEP = 1 << 4,
  ST_TERMINATED = 1 << 5,
  ST_ERROR = 1 << 6
} ModelState;

#define ST_RUNNING (ST_INIT | ST_EVENT | ST_CONT | ST_STEP)
#define ST_ANY (ST_INSTANTIATED | ST_RUNNING | ST_TERMINATED | ST_ERROR)

enum { LOG_WARNING = 0, LOG_ERROR = 1, LOG_ALL = 2, N_LOG = 3 };
static const char* LOG_NAMES[N_LOG] = {"logStatusWarning", "logStatusError", "logAll"};

typedef struct {
  char* name;
  fmi2CallbackFunctions cb;
  int logging_on;
  int log_enabled[N_LOG];
  ModelState state;
} FmuBase;

/* ---- logging -------------------------------------------------------------------------------------------- */

/* Format the message here and hand the logger a plain string (every '%' doubled, since the FMI message is a
 * printf format): no variadic arguments, so a logger that does not format (a ctypes callback without fmpy's
 * proxy) still receives the text. */
static void vlog_to(const fmi2CallbackFunctions* cb, fmi2String name, fmi2Status status, const char* category,
                    const char* fmt, va_list ap) {
  char buf[512], esc[2 * sizeof buf];
  size_t i, k = 0;
  vsnprintf(buf, sizeof buf, fmt, ap);
  for (i = 0; buf[i] && k + 2 < sizeof esc; ++i) {
    if (buf[i] == '%') esc[k++] = '%';
    esc[k++] = buf[i];
  }
  esc[k] = '\0';
  cb->logger(cb->componentEnvironment, name, status, category, esc);
}

static void log_to(const fmi2CallbackFunctions* cb, fmi2String name, const char* fmt, ...) {
  va_list ap;
  if (!cb || !cb->logger) return;
  va_start(ap, fmt);
  vlog_to(cb, name ? name : "?", fmi2Error, "logStatusError", fmt, ap);
  va_end(ap);
}

static void log_msg(void* c, fmi2Status status, int category, const char* fmt, ...) {
  FmuBase* m = (FmuBase*)c;
  va_list ap;
  if (!m || !m->cb.logger || !m->log_enabled[category]) return;
  if (category == LOG_ALL && !m->logging_on) return;
  va_start(ap, fmt);
  vlog_to(&m->cb, m->name, status, LOG_NAMES[category], fmt, ap);
  va_end(ap);
}

#define FAIL(m, ...)                                 \
  do {                                               \
    log_msg((m), fmi2Error, LOG_ERROR, __VA_ARGS__); \
    return fmi2Error;                                \
  } while (0)

static int allowed(void* c, const char* fn, int states) {
  FmuBase* m = (FmuBase*)c;
  if (!m) return 0;
  log_msg(m, fmi2OK, LOG_ALL, "%s", fn);
  if (m->state & states) return 1;
  log_msg(m, fmi2Error, LOG_ERROR, "%s: not allowed in the current state (%d)", fn, (int)m->state);
  m->state = ST_ERROR;
  return 0;
}

/* ---- common functions ------------------------------------------------------------------------------------ */

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
  FmuBase* m = (FmuBase*)c;
  size_t i;
  int k, found;
  if (!allowed(m, "fmi2SetDebugLogging", ST_ANY)) return fmi2Error;
  m->logging_on = loggingOn ? 1 : 0;
  if (nCategories == 0) {
    for (k = 0; k < N_LOG; ++k) m->log_enabled[k] = loggingOn ? 1 : 0;
    m->log_enabled[LOG_ERROR] = 1;
    return fmi2OK;
  }
  for (i = 0; i < nCategories; ++i) {
    found = 0;
    for (k = 0; k < N_LOG; ++k) {
      if (categories[i] && strcmp(categories[i], LOG_NAMES[k]) == 0) {
        m->log_enabled[k] = loggingOn ? 1 : 0;
        found = 1;
      }
    }
    if (!found) FAIL(m, "fmi2SetDebugLogging: unknown log category '%s'", categories[i] ? categories[i] : "(null)");
  }
  return fmi2OK;
}

/* ---- calls of every gpsafe FMU that do not depend on the model ---------------------------------------- */

#define NO_VARIABLES(FN, T)                                                                         \
  fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {            \
    FmuBase* m = (FmuBase*)c;                                                                       \
    (void)vr;                                                                                       \
    (void)value;                                                                                    \
    if (!allowed(m, #FN, ST_ANY & ~ST_ERROR)) return fmi2Error;                                     \
    if (nvr > 0) FAIL(m, #FN ": the model has no variables of this type (vr %u)", (unsigned)vr[0]); \
    return fmi2OK;                                                                                  \
  }

fmi2Status fmi2CancelStep(fmi2Component c) { FAIL(c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
  (void)s;
  (void)value;
  FAIL(c, "fmi2GetStatus: fmi2DoStep never returns fmi2Pending");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
  (void)s;
  (void)value;
  FAIL(c, "fmi2GetIntegerStatus: no integer status is provided");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
  (void)s;
  (void)value;
  FAIL(c, "fmi2GetStringStatus: no string status is provided");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
  (void)vr;
  (void)nvr;
  (void)order;
  (void)value;
  FAIL(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
}

/* The checks of fmi2Instantiate every wrapper makes (callbacks, name, GUID, type), then the FmuBase of a
 * new instance of `size` bytes (zeroed; name copied; logging as asked): NULL on failure (logged). */
static void* base_instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID, const char* guid,
                              const fmi2CallbackFunctions* functions, fmi2Boolean loggingOn, size_t size) {
  FmuBase* m;
  size_t len;
  int k;
  if (!functions || !functions->allocateMemory || !functions->freeMemory) {
    log_to(functions, instanceName, "fmi2Instantiate: allocateMemory and freeMemory callbacks are required");
    return NULL;
  }
  if (!instanceName || !instanceName[0]) {
    log_to(functions, "?", "fmi2Instantiate: missing instance name");
    return NULL;
  }
  if (!fmuGUID || strcmp(fmuGUID, guid) != 0) {
    log_to(functions, instanceName, "fmi2Instantiate: GUID '%s' does not match the FMU's GUID '%s'",
           fmuGUID ? fmuGUID : "(null)", guid);
    return NULL;
  }
  if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
    log_to(functions, instanceName, "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
    return NULL;
  }
  m = (FmuBase*)functions->allocateMemory(1, size);
  if (!m) return NULL;
  len = strlen(instanceName) + 1;
  m->name = (char*)functions->allocateMemory(len, 1);
  if (!m->name) {
    functions->freeMemory(m);
    return NULL;
  }
  memcpy(m->name, instanceName, len);
  m->cb = *functions;
  m->logging_on = loggingOn ? 1 : 0;
  for (k = 0; k < N_LOG; ++k) m->log_enabled[k] = 1;
  m->state = ST_INSTANTIATED;
  return m;
}

/* Free an instance made by base_instantiate (its own buffers freed by the caller first). */
static void base_free(FmuBase* m) {
  fmi2CallbackFreeMemory freeMemory = m->cb.freeMemory;
  freeMemory(m->name);
  freeMemory(m);
}

#endif
