/* Driveline.fmu: a stand-in driveline for coupling tests of HalfCarSuspension.fmu, written the
 * way other tools ship theirs: plain C11 against the standard FMI 2.0 headers, FMI 2.0
 * Co-Simulation only, sharing no code with the Rust FMU. The physics (longitudinal vehicle,
 * driver schedule, engine, brakes, mu-limited tires) is in driveline_model.c, whose top comment
 * lists the equations; the interface is coupled/driveline/modelDescription.xml.
 *
 * This file is the FMI layer: one heap-allocated instance per fmi2Instantiate (no global
 * mutable state), the Co-Simulation state machine, argument checks and logging. A call in the
 * wrong state or with a bad argument is logged (category logStatusError) and refused with
 * fmi2Error, leaving the instance unchanged; a failed integration puts the instance in the
 * error state, from which only fmi2GetReal, fmi2Reset and fmi2FreeInstance remain. The
 * Model Exchange functions and the optional Co-Simulation capabilities the model description
 * does not declare exist (hosts resolve all 44 symbols) and return fmi2Error with a log line. */
#include "driveline_model.h"
#include "fmi2Functions.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The modelDescription.xml guid; a different one means another model's XML. */
#define DRIVELINE_GUID "{19de1b17-8cdb-4afe-b070-a77325dbb82f}"

/* Value references of the inputs and outputs (parameters are slot + 1). */
enum {
    VR_TIRE_LOAD_FRONT = 30,
    VR_TIRE_LOAD_REAR = 31,
    VR_VEHICLE_SPEED = 40,
    VR_PITCH_MOMENT = 41,
    VR_LONGITUDINAL_ACCELERATION = 42,
    VR_DISTANCE = 43,
    VR_TIRE_FORCE_FRONT = 44,
    VR_TIRE_FORCE_REAR = 45,
    VR_DRIVE_TORQUE = 46,
    VR_BRAKE_TORQUE = 47,
};

/* Static axle loads of the default car, N (the inputs' start values). */
#define TIRE_LOAD_FRONT_START 7775.3
#define TIRE_LOAD_REAR_START 10667.7

/* The Co-Simulation states (FMI 2.0 section 4.2.4). */
typedef enum { INSTANTIATED, INITIALIZATION, STEP_COMPLETE, TERMINATED, FAILED } Phase;

#define IN(phase) (1u << (phase))
#define ANY_PHASE (IN(INSTANTIATED) | IN(INITIALIZATION) | IN(STEP_COMPLETE) | IN(TERMINATED) | IN(FAILED))

static const char *phase_name(Phase phase) {
    switch (phase) {
    case INSTANTIATED: return "instantiated";
    case INITIALIZATION: return "initialization mode";
    case STEP_COMPLETE: return "step complete";
    case TERMINATED: return "terminated";
    case FAILED: return "error";
    }
    return "unknown";
}

typedef struct {
    char *instance_name;
    fmi2CallbackFunctions callbacks;
    int log_events;
    int log_errors;
    Phase phase;
    double start_time;
    int stop_time_defined;
    double stop_time;
    double params[PARAM_COUNT];
    AxleLoads loads;
    VehicleState vehicle;
} Driveline;

/* ------------------------------------------------------------------------------- logging */

static void vlog(const Driveline *d, fmi2Status status, const char *category, const char *format,
                 va_list args) {
    if (d == NULL || d->callbacks.logger == NULL) return;
    char text[512];
    vsnprintf(text, sizeof text, format, args);
    /* The logger treats the message as a printf format: double every '%'. */
    char escaped[2 * sizeof text];
    size_t j = 0;
    for (size_t i = 0; text[i] != '\0' && j + 2 < sizeof escaped; ++i) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    d->callbacks.logger(d->callbacks.componentEnvironment, d->instance_name, status, category,
                        escaped);
}

/* Logs at fmi2Error and returns fmi2Error. */
static fmi2Status fail(const Driveline *d, const char *format, ...) {
    if (d != NULL && d->log_errors) {
        va_list args;
        va_start(args, format);
        vlog(d, fmi2Error, "logStatusError", format, args);
        va_end(args);
    }
    return fmi2Error;
}

static void log_event(const Driveline *d, const char *format, ...) {
    if (d == NULL || !d->log_events) return;
    va_list args;
    va_start(args, format);
    vlog(d, fmi2OK, "logEvents", format, args);
    va_end(args);
}

static void on_model_event(void *context, const VehicleState *s, DriverMode from,
                           const char *what) {
    log_event((const Driveline *)context, "t = %.6f s: %s (%s -> %s) at v = %.4f m/s, x = %.3f m",
              s->time, what, driveline_mode_name(from), driveline_mode_name(s->mode), s->speed,
              s->distance);
}

/* ------------------------------------------------------------------------------- checks */

/* Casts the component; NULL gets fmi2Error (there is no logger to tell). */
#define INSTANCE(c, d) \
    Driveline *d = (Driveline *)(c); \
    if (d == NULL) return fmi2Error

static int allowed(const Driveline *d, const char *function, unsigned phases) {
    if (phases & IN(d->phase)) return 1;
    fail(d, "%s called in state %s: not allowed by FMI 2.0 Co-Simulation", function,
         phase_name(d->phase));
    return 0;
}

#define REQUIRE(d, function, phases) \
    if (!allowed(d, function, phases)) return fmi2Error

static int arrays_ok(const Driveline *d, const char *function, const void *vr, size_t nvr,
                     const void *value) {
    if (nvr > 0 && (vr == NULL || value == NULL)) {
        fail(d, "%s: vr or value is NULL with nvr = %lu", function, (unsigned long)nvr);
        return 0;
    }
    return 1;
}

static int is_parameter(fmi2ValueReference vr) { return vr >= 1 && vr <= PARAM_COUNT; }
static int is_input(fmi2ValueReference vr) {
    return vr == VR_TIRE_LOAD_FRONT || vr == VR_TIRE_LOAD_REAR;
}
static int is_output(fmi2ValueReference vr) {
    return vr >= VR_VEHICLE_SPEED && vr <= VR_BRAKE_TORQUE;
}

/* The state the outputs describe: before fmi2ExitInitializationMode the initial one. */
static VehicleState current_state(const Driveline *d) {
    if (d->phase == INSTANTIATED || d->phase == INITIALIZATION) {
        VehicleState s;
        driveline_initial_state(d->params, d->start_time, &s);
        return s;
    }
    return d->vehicle;
}

static void set_defaults(Driveline *d) {
    for (int i = 0; i < PARAM_COUNT; ++i) d->params[i] = driveline_param_info((ParamSlot)i)->start;
    d->loads.front = TIRE_LOAD_FRONT_START;
    d->loads.rear = TIRE_LOAD_REAR_START;
    d->phase = INSTANTIATED;
    d->start_time = 0.0;
    d->stop_time_defined = 0;
    d->stop_time = 0.0;
    driveline_initial_state(d->params, 0.0, &d->vehicle);
}

/* ------------------------------------------------------------------------------- lifecycle */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2SetDebugLogging", ANY_PHASE);
    if (nCategories == 0) {
        d->log_events = loggingOn ? 1 : 0;
        d->log_errors = loggingOn ? 1 : 0;
        return fmi2OK;
    }
    if (categories == NULL) return fail(d, "fmi2SetDebugLogging: categories is NULL");
    for (size_t i = 0; i < nCategories; ++i) {
        const char *name = categories[i];
        if (name == NULL || (strcmp(name, "logEvents") != 0 && strcmp(name, "logStatusError") != 0))
            return fail(d, "fmi2SetDebugLogging: unknown log category \"%s\" (known: logEvents, "
                           "logStatusError)",
                        name == NULL ? "(null)" : name);
    }
    for (size_t i = 0; i < nCategories; ++i) {
        if (strcmp(categories[i], "logEvents") == 0) d->log_events = loggingOn ? 1 : 0;
        else d->log_errors = loggingOn ? 1 : 0;
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    /* A stack instance only carries the logger for the messages before allocation. */
    char probe_name[128];
    snprintf(probe_name, sizeof probe_name, "%s", instanceName ? instanceName : "Driveline");
    Driveline probe = {.instance_name = probe_name, .callbacks = *functions, .log_errors = 1};
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&probe, "fmi2Instantiate: instanceName is NULL or empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fail(&probe, "fmi2Instantiate: Driveline implements FMI 2.0 Co-Simulation only, not "
                     "Model Exchange");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, DRIVELINE_GUID) != 0) {
        fail(&probe, "fmi2Instantiate: GUID \"%s\" does not match this binary's %s (wrong "
                     "modelDescription.xml)",
             fmuGUID == NULL ? "(null)" : fmuGUID, DRIVELINE_GUID);
        return NULL;
    }
    Driveline *d = calloc(1, sizeof *d);
    size_t name_length = strlen(instanceName);
    char *name = malloc(name_length + 1);
    if (d == NULL || name == NULL) {
        free(d);
        free(name);
        fail(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(name, instanceName, name_length + 1);
    d->instance_name = name;
    d->callbacks = *functions;
    d->log_events = loggingOn ? 1 : 0;
    d->log_errors = 1; /* errors are always reported, unless the host switches them off */
    set_defaults(d);
    return d;
}

void fmi2FreeInstance(fmi2Component c) {
    Driveline *d = (Driveline *)c;
    if (d == NULL) return;
    free(d->instance_name);
    free(d);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2SetupExperiment", IN(INSTANTIATED));
    (void)toleranceDefined; /* fixed substep: the tolerance has nothing to control */
    (void)tolerance;
    if (!isfinite(startTime))
        return fail(d, "fmi2SetupExperiment: startTime %g is not finite", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return fail(d, "fmi2SetupExperiment: stopTime %g is not a finite time >= startTime %g",
                    stopTime, startTime);
    d->start_time = startTime;
    d->stop_time_defined = stopTimeDefined ? 1 : 0;
    d->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2EnterInitializationMode", IN(INSTANTIATED));
    d->phase = INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2ExitInitializationMode", IN(INITIALIZATION));
    if (d->params[P_SPRUNG_MASS] > d->params[P_VEHICLE_MASS])
        return fail(d, "fmi2ExitInitializationMode: sprung_mass %g kg exceeds vehicle_mass %g kg",
                    d->params[P_SPRUNG_MASS], d->params[P_VEHICLE_MASS]);
    driveline_initial_state(d->params, d->start_time, &d->vehicle);
    d->phase = STEP_COMPLETE;
    log_event(d, "t = %.6f s: initialised, v = %.4f m/s, driver %s", d->vehicle.time,
              d->vehicle.speed, driveline_mode_name(d->vehicle.mode));
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2Terminate", IN(STEP_COMPLETE));
    d->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2Reset", ANY_PHASE);
    set_defaults(d);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------- values */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2GetReal", IN(INITIALIZATION) | IN(STEP_COMPLETE) | IN(TERMINATED) | IN(FAILED));
    if (!arrays_ok(d, "fmi2GetReal", vr, nvr, value)) return fmi2Error;
    VehicleState s = current_state(d);
    LongitudinalForces f;
    driveline_outputs(d->params, &s, &d->loads, &f);
    for (size_t i = 0; i < nvr; ++i) {
        fmi2ValueReference r = vr[i];
        if (is_parameter(r)) {
            value[i] = d->params[r - 1];
            continue;
        }
        switch (r) {
        case VR_TIRE_LOAD_FRONT: value[i] = d->loads.front; break;
        case VR_TIRE_LOAD_REAR: value[i] = d->loads.rear; break;
        case VR_VEHICLE_SPEED: value[i] = s.speed; break;
        case VR_PITCH_MOMENT: value[i] = f.pitch_moment; break;
        case VR_LONGITUDINAL_ACCELERATION: value[i] = f.acceleration; break;
        case VR_DISTANCE: value[i] = s.distance; break;
        case VR_TIRE_FORCE_FRONT: value[i] = f.tire_force_front; break;
        case VR_TIRE_FORCE_REAR: value[i] = f.tire_force_rear; break;
        case VR_DRIVE_TORQUE: value[i] = f.drive_torque; break;
        case VR_BRAKE_TORQUE: value[i] = f.brake_torque; break;
        default: return fail(d, "fmi2GetReal: unknown value reference %u", r);
        }
    }
    return fmi2OK;
}

/* Why vr cannot take `v` now, or NULL when it can. */
static const char *set_real_refusal(const Driveline *d, fmi2ValueReference vr, double v) {
    if (is_parameter(vr)) {
        if (d->phase != INSTANTIATED && d->phase != INITIALIZATION)
            return "is a fixed parameter: settable only before fmi2ExitInitializationMode";
        if (!driveline_param_ok((ParamSlot)(vr - 1), v))
            return "is not finite or outside the declared [min, max] range";
        return NULL;
    }
    if (is_input(vr)) return isfinite(v) ? NULL : "is an input and needs a finite value";
    if (is_output(vr)) return "is an output: not settable";
    return "is unknown";
}

static const char *variable_name(fmi2ValueReference vr) {
    static const char *const outputs[] = {"vehicle_speed",  "pitch_moment",
                                          "longitudinal_acceleration", "distance",
                                          "tire_force_front", "tire_force_rear",
                                          "drive_torque",   "brake_torque"};
    if (is_parameter(vr)) return driveline_param_info((ParamSlot)(vr - 1))->name;
    if (vr == VR_TIRE_LOAD_FRONT) return "tire_load_front";
    if (vr == VR_TIRE_LOAD_REAR) return "tire_load_rear";
    if (is_output(vr)) return outputs[vr - VR_VEHICLE_SPEED];
    return "(no such variable)";
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2SetReal", IN(INSTANTIATED) | IN(INITIALIZATION) | IN(STEP_COMPLETE));
    if (!arrays_ok(d, "fmi2SetReal", vr, nvr, value)) return fmi2Error;
    /* All or nothing: check every value before storing any. */
    for (size_t i = 0; i < nvr; ++i) {
        const char *why = set_real_refusal(d, vr[i], value[i]);
        if (why != NULL)
            return fail(d, "fmi2SetReal: value reference %u (%s) = %g refused: it %s", vr[i],
                        variable_name(vr[i]), value[i], why);
    }
    for (size_t i = 0; i < nvr; ++i) {
        if (is_parameter(vr[i])) d->params[vr[i] - 1] = value[i];
        else if (vr[i] == VR_TIRE_LOAD_FRONT) d->loads.front = value[i];
        else d->loads.rear = value[i];
    }
    return fmi2OK;
}

/* Driveline has no Integer, Boolean or String variables: any value reference is unknown. */
static fmi2Status no_variables_of_type(Driveline *d, const char *function, unsigned phases,
                                       const fmi2ValueReference vr[], size_t nvr,
                                       const void *value) {
    REQUIRE(d, function, phases);
    if (!arrays_ok(d, function, vr, nvr, value)) return fmi2Error;
    if (nvr > 0)
        return fail(d, "%s: unknown value reference %u (Driveline has only Real variables)",
                    function, vr[0]);
    return fmi2OK;
}

#define GET_PHASES (IN(INITIALIZATION) | IN(STEP_COMPLETE) | IN(TERMINATED) | IN(FAILED))
#define SET_PHASES (IN(INSTANTIATED) | IN(INITIALIZATION) | IN(STEP_COMPLETE))

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2GetInteger", GET_PHASES, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2GetBoolean", GET_PHASES, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2GetString", GET_PHASES, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2SetInteger", SET_PHASES, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2SetBoolean", SET_PHASES, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    INSTANCE(c, d);
    return no_variables_of_type(d, "fmi2SetString", SET_PHASES, vr, nvr, value);
}

/* ------------------------------------------------------------------------------- stepping */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c, d);
    REQUIRE(d, "fmi2DoStep", IN(STEP_COMPLETE));
    (void)noSetFMUStatePriorToCurrentPoint; /* no FMU state support: nothing to discard */
    double t = currentCommunicationPoint;
    double h = communicationStepSize;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return fail(d, "fmi2DoStep: communication point %g and step %g must be finite with "
                       "step > 0",
                    t, h);
    double tolerance = driveline_time_tolerance(d->vehicle.time);
    if (fabs(t - d->vehicle.time) > tolerance)
        return fail(d, "fmi2DoStep: communication point %.17g s is not the FMU's time %.17g s",
                    t, d->vehicle.time);
    double t_end = t + h;
    if (d->stop_time_defined && t_end > d->stop_time + driveline_time_tolerance(d->stop_time))
        return fail(d, "fmi2DoStep: step to %.17g s passes the stop time %.17g s set in "
                       "fmi2SetupExperiment",
                    t_end, d->stop_time);
    d->vehicle.time = t; /* the master's clock, to the last bit */
    if (driveline_advance(d->params, &d->vehicle, &d->loads, t_end, on_model_event, d) != 0) {
        d->phase = FAILED;
        return fail(d, "fmi2DoStep: integration from %.17g s to %.17g s failed (v = %g m/s, "
                       "x = %g m); the instance is in the error state",
                    t, t_end, d->vehicle.speed, d->vehicle.distance);
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------------- unsupported */

static fmi2Status unsupported(fmi2Component c, const char *function, const char *why) {
    INSTANCE(c, d);
    return fail(d, "%s is not supported: %s", function, why);
}

#define NO_FMU_STATE "canGetAndSetFMUstate and canSerializeFMUstate are false"
#define CS_ONLY "Driveline is a Co-Simulation FMU (no Model Exchange)"
#define SYNCHRONOUS "fmi2DoStep is synchronous and never returns fmi2Pending"

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2GetFMUstate", NO_FMU_STATE);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2SetFMUstate", NO_FMU_STATE);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    return unsupported(c, "fmi2FreeFMUstate", NO_FMU_STATE);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize", NO_FMU_STATE);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    (void)FMUstate;
    (void)serialized;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate", NO_FMU_STATE);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)serialized;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate", NO_FMU_STATE);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep", SYNCHRONOUS); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStatus", SYNCHRONOUS);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetRealStatus", SYNCHRONOUS);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus", SYNCHRONOUS);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetBooleanStatus", SYNCHRONOUS);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus", SYNCHRONOUS);
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return unsupported(c, "fmi2EnterEventMode", CS_ONLY);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return unsupported(c, "fmi2NewDiscreteStates", CS_ONLY);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return unsupported(c, "fmi2EnterContinuousTimeMode", CS_ONLY);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep", CS_ONLY);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return unsupported(c, "fmi2SetTime", CS_ONLY);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return unsupported(c, "fmi2SetContinuousStates", CS_ONLY);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return unsupported(c, "fmi2GetDerivatives", CS_ONLY);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return unsupported(c, "fmi2GetEventIndicators", CS_ONLY);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return unsupported(c, "fmi2GetContinuousStates", CS_ONLY);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return unsupported(c, "fmi2GetNominalsOfContinuousStates", CS_ONLY);
}
