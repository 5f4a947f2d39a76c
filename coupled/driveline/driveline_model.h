/* Longitudinal vehicle of the stand-in driveline FMU: parameters, state and the integrator.
 * No FMI types here: driveline.c wraps this model in the FMI 2.0 Co-Simulation API.
 * The equations are documented at the top of driveline_model.c. SI units throughout. */
#ifndef DRIVELINE_MODEL_H
#define DRIVELINE_MODEL_H

/* Parameter slots; the FMI value reference of a parameter is its slot + 1. */
typedef enum {
    P_VEHICLE_MASS,         /* kg */
    P_SPRUNG_MASS,          /* kg */
    P_CG_HEIGHT,            /* m */
    P_WHEEL_RADIUS,         /* m */
    P_ENGINE_TORQUE_MAX,    /* N.m */
    P_GEAR_RATIO,           /* 1 */
    P_ENGINE_POWER_MAX,     /* W */
    P_BRAKE_TORQUE_MAX,     /* N.m */
    P_BRAKE_SHARE_FRONT,    /* 1 */
    P_DRIVE_SHARE_FRONT,    /* 1 */
    P_FRICTION_COEFFICIENT, /* 1 */
    P_ROLLING_RESISTANCE,   /* 1 */
    P_DRAG_AREA,            /* m2 */
    P_AIR_DENSITY,          /* kg/m3 */
    P_INITIAL_SPEED,        /* m/s */
    P_HOLD_UNTIL,           /* s */
    P_BRAKE_START_TIME,     /* s */
    P_BRAKE_LEVEL,          /* 1 */
    P_BRAKE_RELEASE_SPEED,  /* m/s */
    P_THROTTLE_LEVEL,       /* 1 */
    P_THROTTLE_START_TIME,  /* s */
    P_INTERNAL_STEP,        /* s */
    PARAM_COUNT
} ParamSlot;

/* Name, default and accepted closed range of one parameter (as in modelDescription.xml). */
typedef struct {
    const char *name;
    double start;
    double min; /* -HUGE_VAL when unbounded */
    double max; /* +HUGE_VAL when unbounded */
} ParamInfo;

/* The parameter table, in slot order (read-only). */
const ParamInfo *driveline_param_info(ParamSlot slot);

/* Accepts `value` for `slot` when it is finite and inside the declared range. */
int driveline_param_ok(ParamSlot slot, double value);

/* What the driver does at an instant. */
typedef enum { DRIVER_HOLD, DRIVER_BRAKE, DRIVER_THROTTLE, DRIVER_COAST } DriverMode;

/* Lower-case name of a driver mode, for log messages. */
const char *driveline_mode_name(DriverMode mode);

/* The vertical axle loads from the suspension model (inputs), N. */
typedef struct {
    double front;
    double rear;
} AxleLoads;

/* The continuous and discrete state. */
typedef struct {
    double time;        /* s */
    double speed;       /* m/s, never negative */
    double distance;    /* m */
    int brake_released; /* latch: once braking has ended it never starts again */
    DriverMode mode;    /* mode of the last substep, to report changes */
} VehicleState;

/* Everything the outputs need at one instant. */
typedef struct {
    double acceleration;     /* m/s2 */
    double pitch_moment;     /* N.m, nose up positive */
    double tire_force_front; /* N, forward positive, after the mu limit */
    double tire_force_rear;  /* N */
    double drive_torque;     /* N.m at the wheels, before the mu limit */
    double brake_torque;     /* N.m at the wheels, before the mu limit */
} LongitudinalForces;

/* Called by driveline_advance on a driver-mode change or when the car comes to rest. */
typedef void (*DrivelineEvent)(void *context, const VehicleState *state, DriverMode from,
                               const char *what);

/* The state at the start time: speed initial_speed, distance 0, brake not yet released. */
void driveline_initial_state(const double p[PARAM_COUNT], double start_time, VehicleState *s);

/* The driver's mode at the state's time and speed (does not change the latch). */
DriverMode driveline_driver_mode(const double p[PARAM_COUNT], const VehicleState *s);

/* Acceleration, forces and torques at the state with the loads held; standstill included. */
void driveline_outputs(const double p[PARAM_COUNT], const VehicleState *s, const AxleLoads *loads,
                       LongitudinalForces *out);

/* Integrates from s->time to exactly t_end with the loads held. Returns 0, or -1 when the
 * state became non-finite or the substep count ran away (both mean a model bug). */
int driveline_advance(const double p[PARAM_COUNT], VehicleState *s, const AxleLoads *loads,
                      double t_end, DrivelineEvent on_event, void *context);

/* An event time counts as reached this close before it, s (absorbs the master's clock
 * rounding so a schedule switch lands on the same substep whatever the communication step). */
double driveline_time_tolerance(double t);

#endif
