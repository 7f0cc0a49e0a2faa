/* Test-only stand-in FMUs for the master algorithm (FMI 2.0 Co-Simulation), one engine with
 * three models chosen at compile time: MODEL_ANATOMY, MODEL_MEMBRANE, MODEL_CONTROLLER.
 * Variables live in three arrays (Real, Integer, Boolean); a variable's value reference is
 * its index in its array. vars.h (written by master_support/mod.rs together with the
 * modelDescription.xml, from one list) defines V_<name> and LIST_<family>.
 *
 * The physics are toys with the interfaces of scenarios/system.ssd, made so that the
 * master's algebraic loop has something real to solve: the membrane force is a cubic of
 * the compression; the anatomy solves its (linear) equilibrium with each membrane
 * linearised at the compression the membrane was evaluated at, so that the master's
 * fixed-point iteration across the FMU boundary is Newton's method on the true equilibrium.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include "vars.h"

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
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef struct {
  void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
  void *(*allocateMemory)(size_t, size_t);
  void (*freeMemory)(void *);
  void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
  fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

typedef struct {
  double r[NR > 0 ? NR : 1];
  int i[NI > 0 ? NI : 1];
  int b[NB > 0 ? NB : 1];
  double time;
  long steps;
} Data;

typedef struct {
  Data d;
  Data start;
} Comp;

#define R(name) (c->d.r[V_##name])
#define I(name) (c->d.i[V_##name])
#define B(name) (c->d.b[V_##name])

static void start_values(Data *d);
static void model_init(Comp *c);
static void model_feedthrough(Comp *c);
static void model_step(Comp *c, double h);

/* ------------------------------------------------------------------------------------ */
#if defined(MODEL_MEMBRANE)
/* F(x, u) = k0 y + k3 y^3 with y = x + 0.01 u: a stiffening spring whose preload grows with
 * the piston input u. */
static const double K0 = 500.0, K3 = 1.0e5;
static void start_values(Data *d) { START_VALUES }
static void model_init(Comp *c) { model_feedthrough(c); }
static void model_feedthrough(Comp *c) {
  double y = R(compression) + 0.01 * R(piston);
  R(force) = K0 * y + K3 * y * y * y;
  R(stiffness) = K0 + 3.0 * K3 * y * y;
  R(free_deflection) = 0.01 * R(piston);
  R(sphere_curvature) = 20.0; /* 1 / (0.05 m) */
  R(evaluated_compression) = R(compression);
}
static void model_step(Comp *c, double h) { (void)h; model_feedthrough(c); }

/* ------------------------------------------------------------------------------------ */
#elif defined(MODEL_ANATOMY)
/* Eight membranes act along pose axes AXIS[i] with sign SIGN[i] on a head held by a neck of
 * stiffness KN per axis. Compression x_i = X0 - SIGN_i (o_a + d_a), with o the body offset
 * and d the neck deflection; equilibrium KN d_a = sum_i SIGN_i F_i(x_i) with
 * F_i(x) ~ F_i + k_i (x - xe_i) (linearised at the evaluated compression xe_i). An external
 * moment M (moment_x/y/z) acts on the rotation axes 0..2: KN d_a = sum_i SIGN_i F_i + M_a. */
static const int AXIS[8] = {3, 3, 4, 4, 0, 0, 2, 2};
static const double SIGN[8] = {1, -1, 1, -1, 1, -1, 1, -1};
static const double X0 = 0.06, KN = 2000.0;
static const int FORCE[8] = LIST_force, STIFF[8] = LIST_stiffness, EVAL[8] = LIST_evaluated_compression;
static const int COMPR[8] = LIST_compression, GAP[8] = LIST_gap;
static const int COUCH[6] = LIST_couch, OFFSET[6] = LIST_body_offset, MOMENT[3] = LIST_moment;
static const int BODY[6] = LIST_body, C5[6] = LIST_c5, C2[6] = LIST_c2, SKULL[6] = LIST_skull, Q[5] = LIST_q;
static void start_values(Data *d) { START_VALUES }
static void outputs(Comp *c, const double *dfl) {
  for (int a = 0; a < 6; a++) {
    double base = c->d.r[COUCH[a]] + c->d.r[OFFSET[a]];
    c->d.r[BODY[a]] = base;
    c->d.r[C5[a]] = base + 0.3 * dfl[a];
    c->d.r[C2[a]] = base + 0.6 * dfl[a];
    c->d.r[SKULL[a]] = base + dfl[a];
  }
  for (int i = 0; i < 8; i++) {
    int a = AXIS[i];
    double x = X0 - SIGN[i] * (c->d.r[OFFSET[a]] + dfl[a]);
    c->d.r[COMPR[i]] = x > 0 ? x : 0;
    c->d.r[GAP[i]] = x < 0 ? -x : 0;
  }
  for (int j = 0; j < 5; j++) c->d.r[Q[j]] = dfl[j];
}
static void model_init(Comp *c) {
  double zero[6] = {0, 0, 0, 0, 0, 0};
  outputs(c, zero);
}
static void model_feedthrough(Comp *c) { (void)c; }
static void model_step(Comp *c, double h) {
  (void)h;
  double num[6] = {0}, den[6] = {KN, KN, KN, KN, KN, KN};
  for (int a = 0; a < 3; a++) num[a] += c->d.r[MOMENT[a]];
  for (int i = 0; i < 8; i++) {
    int a = AXIS[i];
    double k = c->d.r[STIFF[i]], F = c->d.r[FORCE[i]], xe = c->d.r[EVAL[i]];
    num[a] += SIGN[i] * (F + k * (X0 - SIGN[i] * c->d.r[OFFSET[a]] - xe));
    den[a] += k;
  }
  double dfl[6];
  for (int a = 0; a < 6; a++) dfl[a] = num[a] / den[a];
  /* Residual of the linearised equilibrium at the solution (zero up to rounding). */
  double res = 0, sum[6] = {0};
  for (int i = 0; i < 8; i++) {
    int a = AXIS[i];
    double x = X0 - SIGN[i] * (c->d.r[OFFSET[a]] + dfl[a]);
    sum[a] += SIGN[i] * (c->d.r[FORCE[i]] + c->d.r[STIFF[i]] * (x - c->d.r[EVAL[i]]));
  }
  for (int a = 0; a < 3; a++) sum[a] += c->d.r[MOMENT[a]];
  for (int a = 0; a < 6; a++) res += fabs(KN * dfl[a] - sum[a]);
  R(equilibrium_residual) = res;
  outputs(c, dfl);
}

/* ------------------------------------------------------------------------------------ */
#elif defined(MODEL_CONTROLLER)
/* Moves the couch against the measured body pose, and each piston against the measured
 * skull-minus-body pose on its axis. The first outputs are the reference input: couch 0,
 * pistons piston_ref. A deterministic stand-in: no noise, the seed is only recorded. */
static const int AXIS[8] = {3, 3, 4, 4, 0, 0, 2, 2};
static const double SIGN[8] = {1, -1, 1, -1, 1, -1, 1, -1};
static const int PISTON[8] = LIST_piston, CMD[6] = LIST_couch_command, CPOSE[6] = LIST_couch;
static const int MBODY[6] = LIST_measured_body, MSKULL[6] = LIST_measured_skull;
static void start_values(Data *d) { START_VALUES }
static void model_init(Comp *c) {
  for (int a = 0; a < 6; a++) c->d.r[CMD[a]] = 0;
  for (int i = 0; i < 8; i++) c->d.r[PISTON[i]] = R(piston_ref);
  I(status) = 0;
}
static void model_feedthrough(Comp *c) { (void)c; }
static void model_step(Comp *c, double h) {
  (void)h;
  if (!B(valid_body) || !B(valid_skull)) { I(status) = 1; return; }
  for (int a = 0; a < 6; a++) c->d.r[CMD[a]] = c->d.r[CPOSE[a]] - R(gain) * c->d.r[MBODY[a]];
  for (int i = 0; i < 8; i++) {
    int a = AXIS[i];
    double e = c->d.r[MSKULL[a]] - c->d.r[MBODY[a]];
    double u = c->d.r[PISTON[i]] + SIGN[i] * 20.0 * e;
    c->d.r[PISTON[i]] = u < 0 ? 0 : (u > 1 ? 1 : u);
  }
  I(status) = 0;
}
#else
#error "define MODEL_ANATOMY, MODEL_MEMBRANE or MODEL_CONTROLLER"
#endif

/* ---------------------------------- FMI 2.0 glue ------------------------------------ */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String u,
                                     const fmi2CallbackFunctions *f, fmi2Boolean v, fmi2Boolean l) {
  (void)n; (void)u; (void)f; (void)v; (void)l;
  if (t != fmi2CoSimulation || strcmp(g, GUID) != 0) return NULL;
  Comp *c = calloc(1, sizeof(Comp));
  start_values(&c->start);
  c->d = c->start;
  return c;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean o, size_t n, const fmi2String x[]) { (void)c; (void)o; (void)n; (void)x; return fmi2OK; }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0, fmi2Boolean d, fmi2Real e) { (void)a; (void)b; (void)d; (void)e; ((Comp *)c)->d.time = t0; return fmi2OK; }
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { model_init((Comp *)c); return fmi2OK; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { Comp *x = c; x->d = x->start; return fmi2OK; }
#define GETSET(T, F, arr, n)                                                                  \
  EXPORT fmi2Status fmi2Get##F(fmi2Component c, const fmi2ValueReference vr[], size_t k, T v[]) { \
    Comp *x = c; model_feedthrough(x);                                                        \
    for (size_t j = 0; j < k; j++) { if (vr[j] >= (n)) return fmi2Error; v[j] = x->d.arr[vr[j]]; } \
    return fmi2OK; }                                                                          \
  EXPORT fmi2Status fmi2Set##F(fmi2Component c, const fmi2ValueReference vr[], size_t k, const T v[]) { \
    Comp *x = c;                                                                              \
    for (size_t j = 0; j < k; j++) { if (vr[j] >= (n)) return fmi2Error; x->d.arr[vr[j]] = v[j]; } \
    return fmi2OK; }
GETSET(fmi2Real, Real, r, NR)
GETSET(fmi2Integer, Integer, i, NI)
GETSET(fmi2Boolean, Boolean, b, NB)
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t k, fmi2String v[]) { (void)c; (void)vr; (void)k; (void)v; return fmi2Error; }
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t k, const fmi2String v[]) { (void)c; (void)vr; (void)k; (void)v; return fmi2Error; }
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
  if (*s == NULL) *s = malloc(sizeof(Data));
  memcpy(*s, &((Comp *)c)->d, sizeof(Data));
  return fmi2OK;
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { memcpy(&((Comp *)c)->d, s, sizeof(Data)); return fmi2OK; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; free(*s); *s = NULL; return fmi2OK; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; *n = sizeof(Data); return fmi2OK; }
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c; if (n < sizeof(Data)) return fmi2Error; memcpy(b, s, sizeof(Data)); return fmi2OK; }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c; if (n < sizeof(Data)) return fmi2Error; if (*s == NULL) *s = malloc(sizeof(Data)); memcpy(*s, b, sizeof(Data)); return fmi2OK; }
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) { (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error; }
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean x) {
  (void)x; Comp *p = c; model_step(p, h); p->d.time = t + h; p->d.steps++; return fmi2OK;
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, fmi2StatusKind s, fmi2Status *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) { if (s != fmi2LastSuccessfulTime) return fmi2Discard; *v = ((Comp *)c)->d.time; return fmi2OK; }
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, fmi2StatusKind s, fmi2Integer *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, fmi2StatusKind s, fmi2String *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
