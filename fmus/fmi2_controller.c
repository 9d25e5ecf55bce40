/*
 * gpsafe FMI 2.0 Co-Simulation wrapper of a controller (gpsafe.deploy.export_controller_fmu).
 *
 * The controller is the standalone C library of gpsafe.deploy.export_c (gpsafe_<name>.c/.h and the
 * CasADi-generated step); "gpsafe_controller.h", written by the exporter, maps its functions to GPC_* and
 * gives the sizes, GUID and start values.  The instance state machine, logging and the checks of
 * fmi2Instantiate are the ones every gpsafe FMU shares (fmi2_common.h).
 *
 * Value references, Real (one store r[]):
 *   [0, NX)          inputs: the measured state
 *   [VR_R, +NR)      inputs: the reference input u_ref (NR = NU, or 0 when the reference is compiled in)
 *   [VR_DET, +ND)    input: fault detected (> 0.5; ND = 1 only when the method uses a detection time)
 *   [VR_U, +NU)      outputs: the safe input
 *   [VR_G, +NG)      outputs: diagnostics (barrier levels, margins, slack, ...)
 *   [VR_K, +NK)      tunable parameters: the run-time settings (fault_time, fault_time_tol)
 * Integer: 0 = status (an Enumeration with the gpsafe.Status names).
 *
 * Semantics (a sampled controller with direct feedthrough): the outputs are the controller's step at the
 * current inputs, time and controller state; fmi2DoStep(t, h) commits that step (the controller state moves
 * on, e.g. an estimator update) and advances the time to t + h.  A master that reads the outputs after
 * setting the inputs at t (Gauss-Seidel: controller outputs, then the plant's step) runs the sampled loop
 * u_k = controller(x(t_k)) held over [t_k, t_k + h].  The whole controller state is in the instance (a
 * plain copy), so fmi2GetFMUstate/SetFMUstate and their serialization restore it bit for bit.
 */
#include "fmi2_common.h"
#include "gpsafe_controller.h"

#define NX GPC_NX
#define NU GPC_NU
#define NR GPC_NR
#define ND GPC_NDET
#define NG GPC_NG
#define NK GPC_NK
#define VR_R (NX)
#define VR_DET (NX + NR)
#define VR_U (NX + NR + ND)
#define VR_G (VR_U + NU)
#define VR_K (VR_G + NG)
#define NVR (VR_K + NK)
#define WORK_DOUBLES ((GPC_WORK_BYTES + sizeof(double) - 1) / sizeof(double))

typedef struct {
  double t;
  int dirty; /* outputs out of date */
  int status;
  double r[NVR];
  double work[WORK_DOUBLES]; /* the controller library's work area: its whole state */
} Snapshot;

typedef struct {
  FmuBase base; /* first: an instance is an FmuBase */
  Snapshot v;
} Model;

static void reset_values(Model* m) {
  int i;
  memset(&m->v, 0, sizeof(Snapshot));
  for (i = 0; i < NX; ++i) m->v.r[i] = GPC_X_START[i];
  for (i = 0; i < NK; ++i) m->v.r[VR_K + i] = GPC_K_START[i];
  GPC_INIT(m->v.work);
  m->v.status = -1;
  m->v.dirty = 1;
}

/* The outputs at the current inputs, time and controller state (not committed). */
static int update_outputs(Model* m) {
  int i, rc;
  const double* diag;
  if (!m->v.dirty) return 0;
  rc = GPC_COMPUTE(m->v.r, NR ? m->v.r + VR_R : NULL, m->v.t, ND ? m->v.r[VR_DET] > 0.5 : 0, m->v.work);
  if (rc) return rc;
  for (i = 0; i < NU; ++i) m->v.r[VR_U + i] = GPC_INPUT(m->v.work)[i];
  diag = GPC_DIAGNOSTICS(m->v.work);
  for (i = 0; i < NG; ++i) m->v.r[VR_G + i] = diag[GPC_G_INDEX[i]];
  m->v.status = GPC_STATUS(m->v.work);
  m->v.dirty = 0;
  return 0;
}

static const char* error_text(int rc) {
  switch (rc) {
    case 1:
      return "the controller step failed (a GP posterior or the program was not finite)";
    case 2:
      return "a non-finite measured state, reference input or time";
    case 3:
      return "the controller step produced a non-finite input or controller state";
    default:
      return "unknown error";
  }
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
  Model* m;
  (void)fmuResourceLocation;
  (void)visible;
  if (fmuType != fmi2CoSimulation) {
    log_to(functions, instanceName, "fmi2Instantiate: this controller FMU is Co-Simulation only");
    return NULL;
  }
  m = (Model*)base_instantiate(instanceName, fmuType, fmuGUID, GPS_GUID, functions, loggingOn, sizeof(Model));
  if (!m) return NULL;
  if (GPC_WORK_SIZE() > sizeof(m->v.work)) {
    log_to(functions, instanceName, "fmi2Instantiate: the controller's work area does not fit (build mismatch)");
    base_free(&m->base);
    return NULL;
  }
  reset_values(m);
  log_msg(m, fmi2OK, LOG_ALL, "fmi2Instantiate: %s", GPS_MODEL_IDENTIFIER);
  return m;
}

void fmi2FreeInstance(fmi2Component c) {
  Model* m = (Model*)c;
  if (!m) return;
  log_msg(m, fmi2OK, LOG_ALL, "fmi2FreeInstance");
  base_free(&m->base);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  Model* m = (Model*)c;
  (void)toleranceDefined;
  (void)tolerance;
  if (!allowed(m, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
  if (!isfinite(startTime)) FAIL(m, "fmi2SetupExperiment: startTime is not finite");
  if (stopTimeDefined && stopTime < startTime) FAIL(m, "fmi2SetupExperiment: stopTime < startTime");
  m->v.t = startTime;
  m->v.dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2EnterInitializationMode", ST_INSTANTIATED)) return fmi2Error;
  m->base.state = ST_INIT;
  m->v.dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2ExitInitializationMode", ST_INIT)) return fmi2Error;
  /* the outputs are computed when read (the inputs' start values need not be a valid state) */
  m->base.state = ST_STEP;
  return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2Terminate", ST_STEP)) return fmi2Error;
  m->base.state = ST_TERMINATED;
  return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2Reset", ST_ANY)) return fmi2Error;
  reset_values(m);
  m->base.state = ST_INSTANTIATED;
  return fmi2OK;
}

/* ---- getters and setters ---------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  Model* m = (Model*)c;
  size_t i;
  int rc;
  if (!allowed(m, "fmi2GetReal", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (nvr > 0 && (!vr || !value)) FAIL(m, "fmi2GetReal: NULL argument");
  for (i = 0; i < nvr; ++i) {
    if (vr[i] >= NVR) FAIL(m, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
    if (vr[i] >= VR_U && vr[i] < VR_K && (m->base.state & (ST_INIT | ST_STEP))) {
      rc = update_outputs(m);
      if (rc) FAIL(m, "fmi2GetReal: %s", error_text(rc));
    }
    value[i] = m->v.r[vr[i]];
  }
  return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  Model* m = (Model*)c;
  size_t i;
  fmi2ValueReference v;
  if (!allowed(m, "fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP)) return fmi2Error;
  if (nvr > 0 && (!vr || !value)) FAIL(m, "fmi2SetReal: NULL argument");
  for (i = 0; i < nvr; ++i) {
    v = vr[i];
    if (v >= NVR) FAIL(m, "fmi2SetReal: unknown value reference %u", (unsigned)v);
    if (v >= VR_U && v < VR_K) FAIL(m, "fmi2SetReal: value reference %u is an output", (unsigned)v);
    if (!isfinite(value[i])) FAIL(m, "fmi2SetReal: value for reference %u is not finite", (unsigned)v);
    m->v.r[v] = value[i];
    /* a setting is a run-time value of the controller state: set there too */
    if (v >= VR_K) GPC_STATE(m->v.work)[GPC_K_INDEX[v - VR_K]] = value[i];
  }
  m->v.dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  Model* m = (Model*)c;
  size_t i;
  int rc;
  if (!allowed(m, "fmi2GetInteger", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (nvr > 0 && (!vr || !value)) FAIL(m, "fmi2GetInteger: NULL argument");
  for (i = 0; i < nvr; ++i) {
    if (vr[i] != 0) FAIL(m, "fmi2GetInteger: unknown value reference %u", (unsigned)vr[i]);
    if (m->base.state & (ST_INIT | ST_STEP)) {
      rc = update_outputs(m);
      if (rc) FAIL(m, "fmi2GetInteger: %s", error_text(rc));
    }
    value[i] = m->v.status;
  }
  return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  Model* m = (Model*)c;
  (void)value;
  if (!allowed(m, "fmi2SetInteger", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (nvr > 0) FAIL(m, "fmi2SetInteger: value reference %u is an output (status)", vr ? (unsigned)vr[0] : 0u);
  return fmi2OK;
}

NO_VARIABLES(fmi2GetBoolean, fmi2Boolean)
NO_VARIABLES(fmi2GetString, fmi2String)
NO_VARIABLES(fmi2SetBoolean, const fmi2Boolean)
NO_VARIABLES(fmi2SetString, const fmi2String)

/* ---- FMU state: the instance's Snapshot, copied -------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2GetFMUstate", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (!s) FAIL(m, "fmi2GetFMUstate: NULL argument");
  if (!*s) {
    *s = m->base.cb.allocateMemory(1, sizeof(Snapshot));
    if (!*s) FAIL(m, "fmi2GetFMUstate: out of memory");
  }
  memcpy(*s, &m->v, sizeof(Snapshot));
  return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2SetFMUstate", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (!s) FAIL(m, "fmi2SetFMUstate: NULL state");
  memcpy(&m->v, s, sizeof(Snapshot));
  return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2FreeFMUstate", ST_ANY)) return fmi2Error;
  if (!s) FAIL(m, "fmi2FreeFMUstate: NULL argument");
  if (*s) m->base.cb.freeMemory(*s);
  *s = NULL;
  return fmi2OK;
}

/* serialized: the GUID (with its terminating 0), then the Snapshot's bytes */
#define SERIAL_SIZE (sizeof(GPS_GUID) + sizeof(Snapshot))

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2SerializedFMUstateSize", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (!s || !n) FAIL(m, "fmi2SerializedFMUstateSize: NULL argument");
  *n = SERIAL_SIZE;
  return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2SerializeFMUstate", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (!s || !b) FAIL(m, "fmi2SerializeFMUstate: NULL argument");
  if (n < SERIAL_SIZE)
    FAIL(m, "fmi2SerializeFMUstate: buffer of %u bytes, need %u", (unsigned)n, (unsigned)SERIAL_SIZE);
  memcpy(b, GPS_GUID, sizeof(GPS_GUID));
  memcpy(b + sizeof(GPS_GUID), s, sizeof(Snapshot));
  return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2DeSerializeFMUstate", ST_ANY & ~ST_ERROR)) return fmi2Error;
  if (!s || !b) FAIL(m, "fmi2DeSerializeFMUstate: NULL argument");
  if (n != SERIAL_SIZE || memcmp(b, GPS_GUID, sizeof(GPS_GUID)) != 0)
    FAIL(m, "fmi2DeSerializeFMUstate: not a serialized state of this FMU (%u bytes)", (unsigned)n);
  if (!*s) {
    *s = m->base.cb.allocateMemory(1, sizeof(Snapshot));
    if (!*s) FAIL(m, "fmi2DeSerializeFMUstate: out of memory");
  }
  memcpy(*s, b + sizeof(GPS_GUID), sizeof(Snapshot));
  return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
  (void)vUnknown_ref;
  (void)nUnknown;
  (void)vKnown_ref;
  (void)nKnown;
  (void)dvKnown;
  (void)dvUnknown;
  FAIL((Model*)c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=\"false\")");
}

/* ---- Model Exchange: not provided (Co-Simulation only) ------------------------------------------------- */

#define NOT_ME(FN, ARGS) \
  fmi2Status FN ARGS { FAIL((Model*)c, #FN ": this controller FMU is Co-Simulation only"); }
NOT_ME(fmi2EnterEventMode, (fmi2Component c))
NOT_ME(fmi2NewDiscreteStates, (fmi2Component c, fmi2EventInfo* info))
NOT_ME(fmi2EnterContinuousTimeMode, (fmi2Component c))
NOT_ME(fmi2CompletedIntegratorStep, (fmi2Component c, fmi2Boolean a, fmi2Boolean* b, fmi2Boolean* d))
NOT_ME(fmi2SetTime, (fmi2Component c, fmi2Real time))
NOT_ME(fmi2SetContinuousStates, (fmi2Component c, const fmi2Real x[], size_t nx))
NOT_ME(fmi2GetDerivatives, (fmi2Component c, fmi2Real d[], size_t nx))
NOT_ME(fmi2GetEventIndicators, (fmi2Component c, fmi2Real e[], size_t ni))
NOT_ME(fmi2GetContinuousStates, (fmi2Component c, fmi2Real x[], size_t nx))
NOT_ME(fmi2GetNominalsOfContinuousStates, (fmi2Component c, fmi2Real x[], size_t nx))

/* ---- Co-Simulation ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
  (void)vr;
  (void)nvr;
  (void)order;
  (void)value;
  FAIL((Model*)c, "fmi2SetRealInputDerivatives: inputs are sampled (canInterpolateInputs=\"false\")");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
  Model* m = (Model*)c;
  int rc;
  (void)noSetFMUStatePriorToCurrentPoint;
  if (!allowed(m, "fmi2DoStep", ST_STEP)) return fmi2Error;
  if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize))
    FAIL(m, "fmi2DoStep: communicationStepSize must be positive, got %g", communicationStepSize);
  if (fabs(currentCommunicationPoint - m->v.t) > 1e-9 * (1.0 + fabs(m->v.t)))
    FAIL(m, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU time %.17g", currentCommunicationPoint,
         m->v.t);
  rc = update_outputs(m);
  if (rc) {
    m->base.state = ST_ERROR;
    FAIL(m, "fmi2DoStep at t = %g: %s", m->v.t, error_text(rc));
  }
  GPC_COMMIT(m->v.work);
  m->v.t = currentCommunicationPoint + communicationStepSize;
  m->v.dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2GetRealStatus", ST_STEP | ST_TERMINATED)) return fmi2Error;
  if (s != fmi2LastSuccessfulTime || !value) FAIL(m, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided");
  *value = m->v.t;
  return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
  Model* m = (Model*)c;
  if (!allowed(m, "fmi2GetBooleanStatus", ST_STEP | ST_TERMINATED)) return fmi2Error;
  if (s != fmi2Terminated || !value) FAIL(m, "fmi2GetBooleanStatus: only fmi2Terminated is provided");
  *value = fmi2False;
  return fmi2OK;
}
