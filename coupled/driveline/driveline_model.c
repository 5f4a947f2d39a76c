/* Longitudinal vehicle of the stand-in driveline FMU.
 *
 * States: speed v >= 0 (m/s) and distance x (m); x' = v, m v' = F_f + F_r - F_roll - F_aero.
 * Inputs (held over a step): axle vertical loads Fz_f, Fz_r (N) from the suspension model.
 *
 * Driver schedule (time t, latch `released` starts false):
 *   t < hold_until                                  HOLD: drive torque = r (F_roll + F_aero(v)),
 *                                                         so a = 0 while the engine can give it
 *   t >= brake_start_time, not released, v > v_rel  BRAKE at brake_level; when v falls to
 *                                                         v_rel = brake_release_speed the brake is
 *                                                         released for good (latch)
 *   t >= throttle_start_time                        THROTTLE at throttle_level
 *   otherwise                                       COAST (no torque)
 *
 * Torques at the wheels (before the tire limit), G = gear_ratio, r = wheel_radius:
 *   engine speed  w_e = G v / r
 *   engine torque T_e = min(demand, P_max / w_e)   demand = throttle_level T_e,max (THROTTLE),
 *                                                   min(r (F_roll + F_aero) / G, T_e,max) (HOLD)
 *   drive torque  T_d = G T_e             (one gear, no losses: wheel power = T_e w_e <= P_max)
 *   brake torque  T_b = brake_level T_b,max (BRAKE only)
 * Axle forces, s_d = drive_share_front, s_b = brake_share_front, mu = friction_coefficient:
 *   F_f = clamp((s_d T_d - s_b T_b) / r,             -mu max(Fz_f, 0), +mu max(Fz_f, 0))
 *   F_r = clamp(((1-s_d) T_d - (1-s_b) T_b) / r,     -mu max(Fz_r, 0), +mu max(Fz_r, 0))
 * Resistances: F_roll = c_rr m g (g = 9.81 m/s2) while moving; F_aero = 1/2 rho CdA v |v|.
 * Outputs: a = v', pitch_moment = sprung_mass a cg_height (nose up positive: braking, a < 0,
 * pitches the nose down), tire forces F_f, F_r, torques T_d, T_b.
 *
 * Standstill (v = 0): the car moves off only when the forces of a moving car would accelerate
 * it, a(0+) > 0; otherwise brakes and rolling resistance hold it as static friction: a = 0,
 * and each tire force is reported as max(F, 0) (a brake torque against a car at rest transmits
 * nothing to the road). v never becomes negative: there is no creep back.
 *
 * Integration: classical Runge-Kutta 4 with the fixed substep internal_step, the driver mode
 * fixed over a substep. A substep is shortened to land exactly on the step end and on each
 * schedule time (hold_until, brake_start_time, throttle_start_time). When v crosses the
 * brake release speed (braking) or 0 (otherwise) inside a substep, the substep is redone up to
 * the crossing found by linear interpolation of v (exact for constant deceleration), v is set
 * to the crossing speed and the integration continues in the new mode. */
#include "driveline_model.h"

#include <math.h>
#include <stddef.h>

#define GRAVITY 9.81 /* m/s2 */

static const ParamInfo PARAMS[PARAM_COUNT] = {
    [P_VEHICLE_MASS] = {"vehicle_mass", 1880.0, 1.0, HUGE_VAL},
    [P_SPRUNG_MASS] = {"sprung_mass", 1700.0, 0.0, HUGE_VAL},
    [P_CG_HEIGHT] = {"cg_height", 0.55, 0.0, HUGE_VAL},
    [P_WHEEL_RADIUS] = {"wheel_radius", 0.3, 0.01, HUGE_VAL},
    [P_ENGINE_TORQUE_MAX] = {"engine_torque_max", 250.0, 0.0, HUGE_VAL},
    [P_GEAR_RATIO] = {"gear_ratio", 12.0, 0.1, HUGE_VAL},
    [P_ENGINE_POWER_MAX] = {"engine_power_max", 100000.0, 0.0, HUGE_VAL},
    [P_BRAKE_TORQUE_MAX] = {"brake_torque_max", 6000.0, 0.0, HUGE_VAL},
    [P_BRAKE_SHARE_FRONT] = {"brake_share_front", 0.65, 0.0, 1.0},
    [P_DRIVE_SHARE_FRONT] = {"drive_share_front", 0.0, 0.0, 1.0},
    [P_FRICTION_COEFFICIENT] = {"friction_coefficient", 1.0, 0.0, HUGE_VAL},
    [P_ROLLING_RESISTANCE] = {"rolling_resistance", 0.012, 0.0, HUGE_VAL},
    [P_DRAG_AREA] = {"drag_area", 0.7, 0.0, HUGE_VAL},
    [P_AIR_DENSITY] = {"air_density", 1.2, 0.0, HUGE_VAL},
    [P_INITIAL_SPEED] = {"initial_speed", 0.0, 0.0, HUGE_VAL},
    [P_HOLD_UNTIL] = {"hold_until", 0.0, -HUGE_VAL, HUGE_VAL},
    [P_BRAKE_START_TIME] = {"brake_start_time", 1e9, -HUGE_VAL, HUGE_VAL},
    [P_BRAKE_LEVEL] = {"brake_level", 0.0, 0.0, 1.0},
    [P_BRAKE_RELEASE_SPEED] = {"brake_release_speed", 0.0, 0.0, HUGE_VAL},
    [P_THROTTLE_LEVEL] = {"throttle_level", 0.0, 0.0, 1.0},
    [P_THROTTLE_START_TIME] = {"throttle_start_time", 0.0, -HUGE_VAL, HUGE_VAL},
    /* Below 1 us a 10 s run costs 1e7 substeps; above 1 ms the RK4 error shows. */
    [P_INTERNAL_STEP] = {"internal_step", 1e-4, 1e-6, 1e-3},
};

const ParamInfo *driveline_param_info(ParamSlot slot) {
    return (slot >= 0 && slot < PARAM_COUNT) ? &PARAMS[slot] : NULL;
}

int driveline_param_ok(ParamSlot slot, double value) {
    const ParamInfo *info = driveline_param_info(slot);
    return info != NULL && isfinite(value) && value >= info->min && value <= info->max;
}

const char *driveline_mode_name(DriverMode mode) {
    switch (mode) {
    case DRIVER_HOLD: return "hold";
    case DRIVER_BRAKE: return "brake";
    case DRIVER_THROTTLE: return "throttle";
    case DRIVER_COAST: return "coast";
    }
    return "unknown";
}

double driveline_time_tolerance(double t) { return 1e-9 + 1e-13 * fabs(t); }

static int reached(double t, double event_time) {
    return t >= event_time - driveline_time_tolerance(event_time);
}

void driveline_initial_state(const double p[PARAM_COUNT], double start_time, VehicleState *s) {
    s->time = start_time;
    s->speed = p[P_INITIAL_SPEED];
    s->distance = 0.0;
    s->brake_released = 0;
    s->mode = DRIVER_COAST;
    s->mode = driveline_driver_mode(p, s);
}

DriverMode driveline_driver_mode(const double p[PARAM_COUNT], const VehicleState *s) {
    if (!reached(s->time, p[P_HOLD_UNTIL])) return DRIVER_HOLD;
    if (!s->brake_released && reached(s->time, p[P_BRAKE_START_TIME]) &&
        s->speed > p[P_BRAKE_RELEASE_SPEED])
        return DRIVER_BRAKE;
    if (reached(s->time, p[P_THROTTLE_START_TIME])) return DRIVER_THROTTLE;
    return DRIVER_COAST;
}

static double rolling_force(const double p[PARAM_COUNT]) {
    return p[P_ROLLING_RESISTANCE] * p[P_VEHICLE_MASS] * GRAVITY;
}

/* v |v| keeps the drag smooth through 0 for Runge-Kutta stages that overshoot a stop. */
static double aero_force(const double p[PARAM_COUNT], double v) {
    return 0.5 * p[P_AIR_DENSITY] * p[P_DRAG_AREA] * v * fabs(v);
}

/* Wheel torque for an engine torque demand, after the engine's power limit. */
static double engine_wheel_torque(const double p[PARAM_COUNT], double v, double demand) {
    double omega_engine = p[P_GEAR_RATIO] * fabs(v) / p[P_WHEEL_RADIUS];
    double torque = demand;
    /* torque * omega > P >= 0 implies omega > 0, so the division is safe. */
    if (torque * omega_engine > p[P_ENGINE_POWER_MAX]) torque = p[P_ENGINE_POWER_MAX] / omega_engine;
    return p[P_GEAR_RATIO] * torque;
}

static void driver_torques(const double p[PARAM_COUNT], DriverMode mode, double v,
                           LongitudinalForces *out) {
    out->drive_torque = 0.0;
    out->brake_torque = 0.0;
    switch (mode) {
    case DRIVER_HOLD:
        if (v > 0.0) {
            double wheel = p[P_WHEEL_RADIUS] * (rolling_force(p) + aero_force(p, v));
            double demand = fmin(wheel / p[P_GEAR_RATIO], p[P_ENGINE_TORQUE_MAX]);
            out->drive_torque = engine_wheel_torque(p, v, demand);
        }
        break;
    case DRIVER_BRAKE: out->brake_torque = p[P_BRAKE_LEVEL] * p[P_BRAKE_TORQUE_MAX]; break;
    case DRIVER_THROTTLE:
        out->drive_torque =
            engine_wheel_torque(p, v, p[P_THROTTLE_LEVEL] * p[P_ENGINE_TORQUE_MAX]);
        break;
    case DRIVER_COAST: break;
    }
}

static double tire_limit(double demand, double mu, double load) {
    double limit = mu * fmax(load, 0.0);
    return fmax(-limit, fmin(limit, demand));
}

/* The forces of a moving car (the brake opposes forward motion) at speed v. */
static void moving_forces(const double p[PARAM_COUNT], DriverMode mode, double v,
                          const AxleLoads *loads, LongitudinalForces *out) {
    double r = p[P_WHEEL_RADIUS];
    double mu = p[P_FRICTION_COEFFICIENT];
    double drive_front = p[P_DRIVE_SHARE_FRONT];
    double brake_front = p[P_BRAKE_SHARE_FRONT];
    driver_torques(p, mode, v, out);
    double demand_front = (drive_front * out->drive_torque - brake_front * out->brake_torque) / r;
    double demand_rear =
        ((1.0 - drive_front) * out->drive_torque - (1.0 - brake_front) * out->brake_torque) / r;
    out->tire_force_front = tire_limit(demand_front, mu, loads->front);
    out->tire_force_rear = tire_limit(demand_rear, mu, loads->rear);
    out->acceleration =
        (out->tire_force_front + out->tire_force_rear - rolling_force(p) - aero_force(p, v)) /
        p[P_VEHICLE_MASS];
}

static double moving_acceleration(const double p[PARAM_COUNT], DriverMode mode, double v,
                                  const AxleLoads *loads) {
    LongitudinalForces f;
    moving_forces(p, mode, v, loads, &f);
    return f.acceleration;
}

/* Static friction at rest: held unless the forces of a moving car would accelerate it. */
static int held_at_rest(const double p[PARAM_COUNT], DriverMode mode, double v,
                        const AxleLoads *loads) {
    return v <= 0.0 && moving_acceleration(p, mode, 0.0, loads) <= 0.0;
}

void driveline_outputs(const double p[PARAM_COUNT], const VehicleState *s, const AxleLoads *loads,
                       LongitudinalForces *out) {
    DriverMode mode = driveline_driver_mode(p, s);
    moving_forces(p, mode, s->speed, loads, out);
    if (s->speed <= 0.0 && out->acceleration <= 0.0) {
        out->acceleration = 0.0;
        out->tire_force_front = fmax(out->tire_force_front, 0.0);
        out->tire_force_rear = fmax(out->tire_force_rear, 0.0);
    }
    out->pitch_moment = p[P_SPRUNG_MASS] * out->acceleration * p[P_CG_HEIGHT];
}

/* One RK4 step of (v, x) over h in a fixed mode. */
static void rk4(const double p[PARAM_COUNT], DriverMode mode, const AxleLoads *loads, double v,
                double x, double h, double *v_out, double *x_out) {
    double a1 = moving_acceleration(p, mode, v, loads);
    double v2 = v + 0.5 * h * a1;
    double a2 = moving_acceleration(p, mode, v2, loads);
    double v3 = v + 0.5 * h * a2;
    double a3 = moving_acceleration(p, mode, v3, loads);
    double v4 = v + h * a3;
    double a4 = moving_acceleration(p, mode, v4, loads);
    *v_out = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    *x_out = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
}

/* The end of the substep starting at t: one internal step, cut at the next schedule time and
 * at t_end (a remainder shorter than the time tolerance is absorbed, not left as a sliver). */
static double substep_end(const double p[PARAM_COUNT], double t, double t_end) {
    double end = t + p[P_INTERNAL_STEP];
    const ParamSlot schedule[] = {P_HOLD_UNTIL, P_BRAKE_START_TIME, P_THROTTLE_START_TIME};
    for (size_t i = 0; i < sizeof schedule / sizeof schedule[0]; ++i) {
        double event_time = p[schedule[i]];
        if (!reached(t, event_time) && event_time < end) end = event_time;
    }
    if (end >= t_end - driveline_time_tolerance(t_end)) end = t_end;
    return end;
}

static void report_mode(const double p[PARAM_COUNT], VehicleState *s, DrivelineEvent on_event,
                        void *context) {
    DriverMode mode = driveline_driver_mode(p, s);
    if (mode != s->mode) {
        DriverMode from = s->mode;
        s->mode = mode;
        if (on_event != NULL) on_event(context, s, from, "driver mode change");
    }
}

int driveline_advance(const double p[PARAM_COUNT], VehicleState *s, const AxleLoads *loads,
                      double t_end, DrivelineEvent on_event, void *context) {
    /* Each substep either advances by a full internal step or ends on one of the three
     * schedule times, a crossing (at most two: release and stop) or t_end. */
    double budget = (t_end - s->time) / p[P_INTERNAL_STEP] + 16.0;
    for (double count = 0.0; s->time < t_end; count += 1.0) {
        if (count > budget) return -1;
        /* Latch the release when braking would start (or go on) below the release speed. */
        if (!s->brake_released && reached(s->time, p[P_HOLD_UNTIL]) &&
            reached(s->time, p[P_BRAKE_START_TIME]) && s->speed <= p[P_BRAKE_RELEASE_SPEED])
            s->brake_released = 1;
        report_mode(p, s, on_event, context);
        DriverMode mode = s->mode;
        double end = substep_end(p, s->time, t_end);
        double h = end - s->time;
        if (held_at_rest(p, mode, s->speed, loads)) {
            s->speed = 0.0;
            s->time = end;
            continue;
        }
        double v_new, x_new;
        rk4(p, mode, loads, s->speed, s->distance, h, &v_new, &x_new);
        double floor_speed = mode == DRIVER_BRAKE ? p[P_BRAKE_RELEASE_SPEED] : 0.0;
        int crossed = mode == DRIVER_BRAKE ? v_new <= floor_speed : v_new < 0.0;
        if (crossed && s->speed > floor_speed) {
            double fraction = (s->speed - floor_speed) / (s->speed - v_new);
            rk4(p, mode, loads, s->speed, s->distance, h * fraction, &v_new, &x_new);
            s->time += h * fraction;
            s->speed = floor_speed;
            s->distance = x_new;
            if (mode == DRIVER_BRAKE) s->brake_released = 1;
            if (s->speed <= 0.0 && on_event != NULL) on_event(context, s, mode, "standstill");
        } else {
            s->time = end;
            s->speed = fmax(v_new, 0.0);
            s->distance = x_new;
        }
        if (!isfinite(s->speed) || !isfinite(s->distance)) return -1;
    }
    s->time = t_end;
    report_mode(p, s, on_event, context);
    return 0;
}
