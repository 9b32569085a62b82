/* The FMU's binary (binaries/linux64/<modelIdentifier>.so): a loader in front of pythonfmu's export
 * library (binaries/linux64/libpythonfmu-export.so, which runs the FMU's Python code).
 *
 * intarder_ros/fmi/build.py compiles it into every FMU it builds (doc/fmi.md). It does two things
 * pythonfmu's library does not:
 * - libpython: pythonfmu's library leaves libpython's symbols to the process that loads it
 *   (NTNU-IHB/PythonFMU#202), so a C master (OMSimulator, the FMI compliance checker, a HIL tool) failed
 *   with "undefined symbol: _Py_NoneStruct" unless libpython was preloaded. This loader loads PYLIB
 *   (the build's libpythonX.Y.so.1.0) RTLD_GLOBAL first, unless the process already has a Python (a
 *   Python host such as fmpy: the FMU then shares that interpreter);
 * - statuses: pythonfmu's library can return only fmi2OK, fmi2Discard (do_step returned False) and
 *   fmi2Fatal (a Python exception, after which the instance is gone). The FMU's Python side logs every
 *   refusal with status fmi2Error; this loader returns the worst status logged during a call when that
 *   is fmi2Error or worse, and fmi2Error for a refused step. It turns pythonfmu's debug logging on
 *   (else no message reaches it) and passes on to the master what the master asked for: every message
 *   with logging on, warnings and errors always.
 * Every other call is passed through unchanged.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef PYLIB
#error "PYLIB (the libpython soname) must be defined"
#endif
#define EXPORT_LIB "libpythonfmu-export.so"

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef int fmi2Status; /* fmi2OK 0, fmi2Warning 1, fmi2Discard 2, fmi2Error 3, fmi2Fatal 4, fmi2Pending 5 */
typedef int fmi2Type;
typedef int fmi2StatusKind;
enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal };

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* one instance: pythonfmu's, the master's callbacks, ours (pythonfmu keeps a pointer to them) */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions master;
    fmi2CallbackFunctions mine;
    int master_logging;
    int worst; /* the worst status logged during the current call */
} Instance;

/* the export library's functions, by name */
#define FMI2_FUNCTIONS(X) \
    X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) \
    X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) \
    X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define DECLARE(name) static void* p_##name;
FMI2_FUNCTIONS(DECLARE)

static pthread_once_t once = PTHREAD_ONCE_INIT;
static char load_error[2048];

static void load(void) {
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&load, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "cannot find the FMU's binary folder");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char* slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    strncat(path, EXPORT_LIB, sizeof path - strlen(path) - 1);
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized") && !dlopen(PYLIB, RTLD_NOW | RTLD_GLOBAL)) {
        snprintf(load_error, sizeof load_error, "cannot load %s, the Python this FMU needs: %s", PYLIB, dlerror());
        return;
    }
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, dlerror());
        return;
    }
#define RESOLVE(name) p_##name = dlsym(lib, #name);
    FMI2_FUNCTIONS(RESOLVE)
    if (!p_fmi2Instantiate || !p_fmi2DoStep)
        snprintf(load_error, sizeof load_error, "%s lacks the FMI 2.0 functions", path);
}

static int loaded(void) {
    pthread_once(&once, load);
    return load_error[0] == '\0';
}

static void relay(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    Instance* s = (Instance*)env;
    if (status > s->worst) s->worst = status;
    if (s->master.logger && (s->master_logging || status >= fmi2Warning))
        s->master.logger(s->master.componentEnvironment, instance, status, category, "%s", message);
}

/* the status of a call: pythonfmu's, or the worst logged during it when that is an error */
static fmi2Status outcome(Instance* s, fmi2Status status) {
    return s->worst >= fmi2Error && s->worst > status ? s->worst : status;
}

#define I(c) ((Instance*)(c))

const char* fmi2GetTypesPlatform(void) { return "default"; }
const char* fmi2GetVersion(void) { return "2.0"; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* functions, fmi2Boolean visible, fmi2Boolean logging) {
    if (!loaded()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Fatal, "logStatusFatal", "%s", load_error);
        return NULL;
    }
    Instance* s = calloc(1, sizeof(Instance));
    if (!s) return NULL;
    if (functions) s->master = *functions;
    s->mine = s->master;
    s->mine.logger = relay;
    s->mine.componentEnvironment = s;
    s->master_logging = logging;
    s->inner = ((fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions*,
                                  fmi2Boolean, fmi2Boolean))p_fmi2Instantiate)(name, type, guid, resources, &s->mine,
                                                                               visible, 1);
    if (!s->inner) {
        free(s);
        return NULL;
    }
    return s;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    ((void (*)(fmi2Component))p_fmi2FreeInstance)(I(c)->inner);
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)n;
    (void)categories;
    I(c)->master_logging = on; /* pythonfmu's stays on: the errors must reach relay() */
    return fmi2OK;
}

/* a call passed through to pythonfmu's library: reset the worst status, call, return the outcome */
#define CALL(fn, type, ...) ((fmi2Status(*) type)p_##fn)(__VA_ARGS__)
#define FORWARD(c, fn, type, ...) \
    do { \
        Instance* s_ = I(c); \
        s_->worst = fmi2OK; \
        return outcome(s_, CALL(fn, type, s_->inner, __VA_ARGS__)); \
    } while (0)
#define FORWARD0(c, fn) \
    do { \
        Instance* s_ = I(c); \
        s_->worst = fmi2OK; \
        return outcome(s_, CALL(fn, (fmi2Component), s_->inner)); \
    } while (0)

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    FORWARD(c, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real),
            tol_defined, tol, start, stop_defined, stop);
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD0(c, fmi2EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD0(c, fmi2ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD0(c, fmi2Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD0(c, fmi2Reset); }
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD0(c, fmi2CancelStep); }

#define GETSET(fn, T) \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, T value[]) { \
        FORWARD(c, fn, (fmi2Component, const fmi2ValueReference*, size_t, T*), vr, n, value); \
    }
GETSET(fmi2GetReal, fmi2Real)
GETSET(fmi2GetInteger, fmi2Integer)
GETSET(fmi2GetBoolean, fmi2Boolean)
GETSET(fmi2GetString, fmi2String)
GETSET(fmi2SetReal, const fmi2Real)
GETSET(fmi2SetInteger, const fmi2Integer)
GETSET(fmi2SetBoolean, const fmi2Boolean)
GETSET(fmi2SetString, const fmi2String)

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_state_prior) {
    Instance* s = I(c);
    s->worst = fmi2OK;
    fmi2Status r = CALL(fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean), s->inner, t, h,
                        no_set_state_prior);
    if (r == fmi2Discard) r = fmi2Error; /* the step was refused (the message says why) */
    return outcome(s, r);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state) {
    FORWARD(c, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate*), state);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    FORWARD(c, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate), state);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* state) {
    FORWARD(c, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate*), state);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) {
    FORWARD(c, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t*), state, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    FORWARD(c, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte*, size_t), state, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state) {
    FORWARD(c, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte*, size_t, fmi2FMUstate*), bytes, size, state);
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    FORWARD(c, fmi2GetDirectionalDerivative,
            (fmi2Component, const fmi2ValueReference*, size_t, const fmi2ValueReference*, size_t, const fmi2Real*,
             fmi2Real*),
            u, nu, z, nz, dv, dz);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    FORWARD(c, fmi2SetRealInputDerivatives,
            (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Integer*, const fmi2Real*), vr, n, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    FORWARD(c, fmi2GetRealOutputDerivatives,
            (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Integer*, fmi2Real*), vr, n, order, value);
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* value) {
    FORWARD(c, fmi2GetStatus, (fmi2Component, fmi2StatusKind, fmi2Status*), k, value);
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* value) {
    FORWARD(c, fmi2GetRealStatus, (fmi2Component, fmi2StatusKind, fmi2Real*), k, value);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* value) {
    FORWARD(c, fmi2GetIntegerStatus, (fmi2Component, fmi2StatusKind, fmi2Integer*), k, value);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* value) {
    FORWARD(c, fmi2GetBooleanStatus, (fmi2Component, fmi2StatusKind, fmi2Boolean*), k, value);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* value) {
    FORWARD(c, fmi2GetStringStatus, (fmi2Component, fmi2StatusKind, fmi2String*), k, value);
}
