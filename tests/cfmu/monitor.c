/*
 * A monitor FMU, written in C apart from cradle: the sixth component of the sixth-FMU test
 * (orchestrator/tests/sixth_fmu.rs). It has six Real inputs skull_rx..skull_tz (rad, m), no
 * outputs, and a String parameter `log`: the file to which each fmi2DoStep appends one line,
 * "t rx ry rz tx ty tz" (%.17g: the inputs' exact bits). Nothing else: it reads and writes no
 * value of the system, so adding it must change no result. No FMU state, any number of
 * instances.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MONITOR_GUID "{0b7f3c52-6a1e-4d8b-9e25-3c4f5a6b7d80}"

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus,
    fmi2PendingStatus,
    fmi2LastSuccessfulTime,
    fmi2Terminated
} fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* Value references: Real 0..5 skull_rx..skull_tz; String 0 log. */
enum { VR_LOG = 0, N_IN = 6 };

typedef struct {
    const fmi2CallbackFunctions *cb;
    char name[128];
    double in[N_IN];
    char log[4096];
    double time;
    int initialised;
} Monitor;

static fmi2Status fail(Monitor *m, const char *msg) {
    m->cb->logger(m->cb->componentEnvironment, m->name, fmi2Error, "logError", "%s", msg);
    return fmi2Error;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions *cb,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)resources; (void)visible; (void)loggingOn;
    if (cb == NULL || cb->logger == NULL) return NULL;
    if (guid == NULL || strcmp(guid, MONITOR_GUID) != 0 || type != fmi2CoSimulation) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logError",
                   "GUID mismatch or not Co-Simulation");
        return NULL;
    }
    Monitor *m = calloc(1, sizeof *m);
    if (m == NULL) return NULL;
    m->cb = cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    return m;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { (void)c; (void)on; (void)n; (void)cats; return fmi2OK; }

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                                      fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Monitor *)c)->time = start;
    return fmi2OK;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Monitor *m = c;
    if (m->log[0] == '\0') return fail(m, "the String parameter `log` (a file name) is not set");
    m->initialised = 1;
    return fmi2OK;
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Monitor *m = c;
    memset(m->in, 0, sizeof m->in);
    m->log[0] = '\0';
    m->time = 0.0;
    m->initialised = 0;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[]) {
    Monitor *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_IN) return fail(m, "fmi2SetReal: no such Real");
        m->in[vr[i]] = value[i];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[]) {
    Monitor *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_IN) return fail(m, "fmi2GetReal: no such Real");
        value[i] = m->in[vr[i]];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String value[]) {
    Monitor *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_LOG) return fail(m, "fmi2SetString: no such String");
        if (m->initialised) return fail(m, "`log` is fixed after initialization");
        snprintf(m->log, sizeof m->log, "%s", value[i] ? value[i] : "");
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String value[]) {
    Monitor *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_LOG) return fail(m, "fmi2GetString: no such String");
        value[i] = m->log;
    }
    return fmi2OK;
}

#define NO_SUCH(fn, T)                                                                        \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v) {     \
        (void)vr; (void)v;                                                                    \
        return n == 0 ? fmi2OK : fail(c, #fn ": the monitor has no such variable");           \
    }
NO_SUCH(fmi2GetInteger, fmi2Integer *)
NO_SUCH(fmi2SetInteger, const fmi2Integer *)
NO_SUCH(fmi2GetBoolean, fmi2Boolean *)
NO_SUCH(fmi2SetBoolean, const fmi2Boolean *)

static fmi2Status unsupported(fmi2Component c, const char *what) { return fail(c, what); }
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate is not supported"); }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate is not supported"); }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate is not supported"); }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)s; (void)b; (void)n; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)b; (void)n; (void)s; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) { (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; return unsupported(c, "not supported"); }
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "not supported"); }

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    Monitor *m = c;
    if (!m->initialised) return fail(m, "fmi2DoStep before initialization");
    if (!(h > 0) || fabs(t - m->time) > 1e-9 * (1.0 + fabs(t)))
        return fail(m, "fmi2DoStep: not at the monitor's time");
    FILE *f = fopen(m->log, "a");
    if (f == NULL) return fail(m, "cannot open the `log` file");
    fprintf(f, "%.17g", t);
    for (int i = 0; i < N_IN; i++) fprintf(f, " %.17g", m->in[i]);
    fputc('\n', f);
    if (fclose(f) != 0) return fail(m, "cannot write the `log` file");
    m->time = t + h;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, fmi2StatusKind s, fmi2Status *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Monitor *)c)->time;
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, fmi2StatusKind s, fmi2Integer *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, fmi2StatusKind s, fmi2String *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
