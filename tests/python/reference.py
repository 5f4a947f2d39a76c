"""Independent reference model of the HalfCarSuspension FMU (DESIGN.md section 3).

Written from the DESIGN text only; it shares no code or numbers with the Rust FMU.

* Plant: DESIGN 3.1, integrated in *absolute* coordinates
  x = [z, theta, zu1, zu2, dz, dtheta, dzu1, dzu2] (the FMU integrates whatever it likes).
* Road: the analytic bump y(x) = 0.1 sin(pi (x - 1) / 0.6) on [1, 1.6] m, else 0 (DESIGN 3.2).
  The FMU interpolates a 1 mm table of the same function; the chord error of linear
  interpolation is <= h^2/8 * max|y''| = 1e-6/8 * 0.1 (pi/0.6)^2 = 3.4e-7 m, i.e. 3.4e-6 of the
  0.1 m bump height; the chord slope errs by up to h/2 max|y''| at an instant, but integrates
  exactly over each segment, so the states differ by O(h^2) only (see `Simulator.outputs`).
* Semi-active (DESIGN 3.3): the self-tuning force (demand clamped to the actuator limit) is
  projected onto what a damper can give, the interval between -damping_min*v and
  -damping_max*v with v = dzs_i - dzu_i (written as a clip between two bounds, no division).
* Comfort (DESIGN 3.4, optional `comfort=True`): the ISO 2631-1 Wk filter as a cascade of its
  four second-order sections in state space, driven by z'' and integrated with the plant, plus
  int a_w^2 dt and int a_w^4 dt as states.
* Controller: DESIGN 3.3, LQR with the cross term from scipy.linalg.solve_continuous_are(s=N),
  and the preview feed-forward evaluated in CLOSED FORM for the analytic sine road through the
  eigen-decomposition of A_cl^T (the FMU uses a tabulated kernel per table segment, a different
  method). `preview_ff_quadrature` evaluates the same integral by adaptive quadrature with
  scipy.linalg.expm; tests/python/test_reference.py checks that both agree (relative 1e-8).
* Integrator: scipy solve_ivp DOP853, rtol 1e-10, atol 1e-13 (states are O(1e-2) m, so the
  absolute floor is ~1e-11 relative), restarted at every instant where the right-hand side is
  not smooth: each wheel crossing x = 1.0 m and x = 1.6 m, the preview point (front wheel +
  preview_distance, the same point for both channels since Tp_2 = Tp_1 + (L1+L2)/V) crossing
  them, and every time an actuator enters or leaves saturation or the semi-active damper
  changes regime (located by solve_ivp events).
* `Simulator.integrate` + `Trajectory.sample` give the outputs at any instants from the dense
  output, vectorised; there the road FEEDTHROUGH (road height and rate in the tire force and
  deflection) is that of the 1 mm table DESIGN 3.2 defines (built here from the formula), since
  the FMU's tire force at an instant sees the segment's chord slope, which differs from the
  analytic y' by up to h/2 max|y''| = 2.6e-3 of the slope; the dynamics keep the analytic road
  (integrated over a segment the chord slope is exact, so the states differ by O(h^2) only).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.integrate
import scipy.linalg

BUMP_START = 1.0
BUMP_END = 1.6
BUMP_HEIGHT = 0.1
BUMP_OMEGA = math.pi / (BUMP_END - BUMP_START)  # rad/m

PASSIVE = 1
SEMI_ACTIVE = 2
SELF_TUNING = 3

GRAVITY = 9.81  # m/s2, DESIGN 3.1 static tire loads
TABLE_STEP = 1e-3  # m, DESIGN 3.2: the bump sampled every 1 mm


@dataclasses.dataclass(frozen=True)
class Params:
    """DESIGN 3.1 Table 1 and 3.3 controller defaults (names as in the FMU)."""

    sprung_mass: float = 1700.0
    pitch_inertia: float = 2704.0
    unsprung_mass_front: float = 100.0
    unsprung_mass_rear: float = 80.0
    spring_stiffness_front: float = 30000.0
    spring_stiffness_rear: float = 20000.0
    damping_front: float = 750.0
    damping_rear: float = 750.0
    tire_stiffness_front: float = 200000.0
    tire_stiffness_rear: float = 200000.0
    tire_damping_front: float = 125.0
    tire_damping_rear: float = 125.0
    cg_to_front_axle: float = 1.6
    cg_to_rear_axle: float = 1.1
    start_position: float = 0.0
    weight_heave_acceleration: float = 1.0
    weight_pitch_acceleration: float = 1.0
    weight_suspension_deflection: float = 100.0
    weight_tire_deflection: float = 300.0
    weight_actuator_force: float = 3e-8
    preview_distance: float = 1.0
    actuator_force_limit: float = 3000.0
    damping_min: float = 0.0
    damping_max: float = 5000.0


# ----------------------------------------------------------------------------- road

def road_height(x):
    x = np.asarray(x, dtype=float)
    on = (x >= BUMP_START) & (x <= BUMP_END)
    return np.where(on, BUMP_HEIGHT * np.sin(BUMP_OMEGA * (x - BUMP_START)), 0.0)


def road_slope(x):
    """y'(x); at the edges the value of the side we are moving into (right limit)."""
    x = np.asarray(x, dtype=float)
    on = (x >= BUMP_START) & (x < BUMP_END)
    return np.where(on, BUMP_HEIGHT * BUMP_OMEGA * np.cos(BUMP_OMEGA * (x - BUMP_START)), 0.0)


# The 1 mm table of DESIGN 3.2 (heights of the formula at 1.000, 1.001, ... 1.600 m; ends 0).
TABLE_X = BUMP_START + TABLE_STEP * np.arange(int(round((BUMP_END - BUMP_START) / TABLE_STEP)) + 1)
TABLE_Y = BUMP_HEIGHT * np.sin(BUMP_OMEGA * (TABLE_X - BUMP_START))
TABLE_Y[0] = TABLE_Y[-1] = 0.0
TABLE_SLOPE = np.diff(TABLE_Y) / np.diff(TABLE_X)


def table_height(x):
    """Linear interpolation of the table; the end heights (0) hold outside it."""
    return np.interp(x, TABLE_X, TABLE_Y)


def table_slope(x):
    """Slope of the table segment holding x (a knot belongs to the segment on its right)."""
    k = np.searchsorted(TABLE_X, x, side="right") - 1
    inside = (k >= 0) & (k < TABLE_SLOPE.size)
    return np.where(inside, TABLE_SLOPE[np.clip(k, 0, TABLE_SLOPE.size - 1)], 0.0)


# ----------------------------------------------------------------------------- comfort filter

def wk_state_space():
    """ISO 2631-1 Wk = Hh Hl Ht Hs (DESIGN 3.4) as (A, B, C, D), a cascade of its sections."""
    import scipy.signal
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * f for f in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q12, q4, q56 = 1 / math.sqrt(2), 0.63, 0.91
    sections = (
        ([1.0, 0.0, 0.0], [1.0, w1 / q12, w1 * w1]),  # Hh, high-pass 0.4 Hz
        ([w2 * w2], [1.0, w2 / q12, w2 * w2]),  # Hl, low-pass 100 Hz
        ([w4 * w4 / w3, w4 * w4], [1.0, w4 / q4, w4 * w4]),  # Ht, (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
        # Hs = (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2), times w6^2/w6^2
        ([1.0, w5 / q56, w5 * w5], [1.0, w6 / q56, w6 * w6]),
    )
    a = np.zeros((0, 0))
    b = np.zeros((0, 1))
    c = np.zeros((1, 0))
    d = np.ones((1, 1))
    for num, den in sections:
        sa, sb, sc, sd = scipy.signal.tf2ss(num, den)
        n0, n1 = a.shape[0], sa.shape[0]
        # input of this section = output of the cascade so far: y = c x + d u
        a = np.block([[a, np.zeros((n0, n1))], [sb @ c, sa]])
        b = np.vstack([b, sb @ d])
        c = np.hstack([sd @ c, sc])
        d = sd @ d
    return a, b[:, 0], c[0], float(d[0, 0])


def _road_point(x):
    """(y(x), y'(x)) of the analytic bump for one float x, as road_height and road_slope."""
    if BUMP_START <= x <= BUMP_END:
        phase = BUMP_OMEGA * (x - BUMP_START)
        slope = BUMP_HEIGHT * BUMP_OMEGA * math.cos(phase) if x < BUMP_END else 0.0
        return BUMP_HEIGHT * math.sin(phase), slope
    return 0.0, 0.0


# ----------------------------------------------------------------------------- plant

@dataclasses.dataclass
class Plant:
    p: Params

    def __post_init__(self):
        p = self.p
        self.ms, self.inertia = p.sprung_mass, p.pitch_inertia
        self.mu = np.array([p.unsprung_mass_front, p.unsprung_mass_rear])
        self.ks = np.array([p.spring_stiffness_front, p.spring_stiffness_rear])
        self.cs = np.array([p.damping_front, p.damping_rear])
        self.kt = np.array([p.tire_stiffness_front, p.tire_stiffness_rear])
        self.ct = np.array([p.tire_damping_front, p.tire_damping_rear])
        self.l1, self.l2 = p.cg_to_front_axle, p.cg_to_rear_axle
        # lever arms of the corners: zs_i = z + arm_i * theta
        self.arm = np.array([self.l1, -self.l2])

    def _per_corner(self, values, x):
        """(2,) corner constants shaped to broadcast against rows of x, (8,) or (8, N)."""
        return values.reshape((2,) + (1,) * (np.ndim(x) - 1))

    def accelerations(self, x, u, zr, dzr, pitch_moment=0.0):
        """DESIGN 3.1 verbatim, absolute coordinates. Returns (ddz, ddtheta, ddzu1, ddzu2).

        x is (8,) or (8, N) (N instants at once), u, zr, dzr (2,) or (2, N)."""
        z, th, zu1, zu2, dz, dth, dzu1, dzu2 = x
        zu = np.array([zu1, zu2])
        dzu = np.array([dzu1, dzu2])
        arm = self._per_corner(self.arm, x)
        zs = z + arm * th
        dzs = dz + arm * dth
        d = zs - zu
        dd = dzs - dzu
        f = -self._per_corner(self.ks, x) * d - self._per_corner(self.cs, x) * dd + u  # on the body, + up
        ddz = (f[0] + f[1]) / self.ms
        ddth = (self.l1 * f[0] - self.l2 * f[1] + pitch_moment) / self.inertia
        tire = self.tire_force(x, zr, dzr)
        ddzu = (-f + tire) / self._per_corner(self.mu, x)
        return ddz, ddth, ddzu[0], ddzu[1]

    def tire_force(self, x, zr, dzr):
        """Dynamic tire force kt (zr - zu) + ct (dzr - dzu) on each wheel (N), DESIGN 3.1."""
        zu = np.array([x[2], x[3]])
        dzu = np.array([x[6], x[7]])
        return self._per_corner(self.kt, x) * (zr - zu) + self._per_corner(self.ct, x) * (dzr - dzu)

    def corner_velocity(self, x):
        """v_i = dzs_i - dzu_i (m/s), the velocity across each suspension."""
        dzs = x[4] + self._per_corner(self.arm, x) * x[5]
        return dzs - np.array([x[6], x[7]])

    def static_tire_loads(self):
        """DESIGN 3.1: Ms g L2/(L1+L2) + mu1 g front, Ms g L1/(L1+L2) + mu2 g rear (N)."""
        share = np.array([self.l2, self.l1]) / (self.l1 + self.l2)
        return self.ms * GRAVITY * share + self.mu * GRAVITY

    def relative_state(self, x, zr):
        """xr = [d1, d2, e1, e2, dz, dtheta, dzu1, dzu2] (DESIGN 3.3); x (8,) or (8, N)."""
        z, th, zu1, zu2, dz, dth, dzu1, dzu2 = x
        zs = z + self._per_corner(self.arm, x) * th
        d = zs - np.array([zu1, zu2])
        e = np.array([zu1, zu2]) - zr
        return np.array([d[0], d[1], e[0], e[1], dz, dth, dzu1, dzu2])

    def relative_model(self):
        """A, B, E of xr' = A xr + B u + E dzr, derived by hand from DESIGN 3.1."""
        ms, inertia, mu, ks, cs, kt, ct = self.ms, self.inertia, self.mu, self.ks, self.cs, self.kt, self.ct
        l1, l2 = self.l1, self.l2
        a = np.zeros((8, 8))
        b = np.zeros((8, 2))
        e = np.zeros((8, 2))
        # d_i' = dz + arm_i dtheta - dzu_i
        a[0, 4], a[0, 5], a[0, 6] = 1.0, l1, -1.0
        a[1, 4], a[1, 5], a[1, 7] = 1.0, -l2, -1.0
        # e_i' = dzu_i - dzr_i
        a[2, 6], a[3, 7] = 1.0, 1.0
        e[2, 0], e[3, 1] = -1.0, -1.0
        # F_i = -ks_i d_i - cs_i (dz + arm_i dtheta - dzu_i) + u_i as a row over xr and u
        frow = np.zeros((2, 8))
        frow[0, 0] = -ks[0]
        frow[0, 4], frow[0, 5], frow[0, 6] = -cs[0], -cs[0] * l1, cs[0]
        frow[1, 1] = -ks[1]
        frow[1, 4], frow[1, 5], frow[1, 7] = -cs[1], cs[1] * l2, cs[1]
        a[4] = (frow[0] + frow[1]) / ms
        b[4] = [1.0 / ms, 1.0 / ms]
        a[5] = (l1 * frow[0] - l2 * frow[1]) / inertia
        b[5] = [l1 / inertia, -l2 / inertia]
        # mu_i zu_i'' = -F_i - kt_i e_i - ct_i (dzu_i - dzr_i)
        for i in range(2):
            a[6 + i] = -frow[i] / mu[i]
            a[6 + i, 2 + i] -= kt[i] / mu[i]
            a[6 + i, 6 + i] -= ct[i] / mu[i]
            b[6 + i, i] = -1.0 / mu[i]
            e[6 + i, i] = ct[i] / mu[i]
        return a, b, e


# ----------------------------------------------------------------------------- controller

@dataclasses.dataclass
class Lqr:
    p: Params

    def __post_init__(self):
        p = self.p
        plant = Plant(p)
        a, b, e = plant.relative_model()
        ca, da = a[4:6, :], b[4:6, :]
        w = np.diag([p.weight_heave_acceleration, p.weight_pitch_acceleration])
        q = ca.T @ w @ ca + np.diag([p.weight_suspension_deflection] * 2
                                    + [p.weight_tire_deflection] * 2 + [0.0] * 4)
        r = da.T @ w @ da + p.weight_actuator_force * np.eye(2)
        n = ca.T @ w @ da
        pm = scipy.linalg.solve_continuous_are(a, b, q, r, s=n)
        k = np.linalg.solve(r, b.T @ pm + n.T)
        acl = a - b @ k
        self.a, self.b, self.e, self.q, self.r, self.n = a, b, e, q, r, n
        self.P, self.K, self.Acl = pm, k, acl
        self.care_residual = a.T @ pm + pm @ a - (pm @ b + n) @ np.linalg.solve(r, b.T @ pm + n.T) + q
        # kernel pieces: g_ch(xi) = expm(Acl^T xi / V) P E[:, ch] = sum_k vec_k exp(lam_k xi / V) coef_k
        lam, vec = np.linalg.eig(acl.T)
        self.lam, self.vec = lam, vec
        self.coef = np.linalg.solve(vec, pm @ e)  # (8, 2)
        self.rinv_bt = np.linalg.solve(r, b.T)  # (2, 8)
        # u_ff = -Re sum_ch ff_map[ch] @ (eigen-wise integrals of channel ch), see preview_ff
        self.ff_map = [self.rinv_bt @ vec * self.coef[:, ch] for ch in range(2)]
        lengths = [p.preview_distance, p.preview_distance + p.cg_to_front_axle + p.cg_to_rear_axle]
        self.lengths = np.array(lengths)

    def preview_ff(self, wheel_x, speed):
        """u_ff = -R^-1 B^T sum_ch int_0^{L_ch} expm(Acl^T xi/V) P E_ch y'(x_ch + xi) dxi.

        (With xi = V tau the DESIGN integral over tau in [0, Tp_ch] of ... dzr_ch(t+tau) becomes
        this integral over xi; the factor V of dzr = V y' cancels against dtau = dxi / V.)
        Closed form for y' = h w cos(w (x - 1)) on [1, 1.6]:
          int_a^b exp(mu xi) cos(w (x0 + xi - 1)) dxi, mu = lam / V, written with
          cos(phi) = (exp(i phi) + exp(-i phi)) / 2.
        Vectorised: wheel_x is (2,) or (2, N) (N instants), the result (2,) or (2, N).
        """
        wx = np.asarray(wheel_x, dtype=float)
        flat = wx.ndim == 1
        if flat and all(min(length, BUMP_END - x0) <= max(0.0, BUMP_START - x0)
                        for length, x0 in zip(self.lengths, wx)):
            return np.zeros(2)  # no bump in view (most of a run): skip the numpy work
        wx = wx.reshape(2, -1)
        s = (self.lam / speed + 1j * BUMP_OMEGA)[:, None]
        out = np.zeros((2, wx.shape[1]))
        for ch in range(2):
            x0 = wx[ch]
            lo = np.maximum(0.0, BUMP_START - x0)
            hi = np.minimum(self.lengths[ch], BUMP_END - x0)
            seen = hi > lo
            # no bump in view: an empty interval (and no exp of a huge argument)
            lo, hi = np.where(seen, lo, 0.0), np.where(seen, hi, 0.0)
            # Only the exp(+i phi) half of the cosine: the eigenvalues, eigenvectors and
            # coefficients come in conjugate pairs, so the exp(-i phi) half is its conjugate
            # and the two halves sum to twice the real part.
            acc = np.exp(1j * BUMP_OMEGA * (x0 - BUMP_START)) * (np.exp(s * hi) - np.exp(s * lo)) / s
            out -= (self.ff_map[ch] @ acc).real
        out *= BUMP_HEIGHT * BUMP_OMEGA
        return out[:, 0] if flat else out

    def preview_ff_quadrature(self, wheel_x, speed):
        """Same integral by adaptive quadrature of expm (slow; used only to check preview_ff)."""
        pe = self.P @ self.e
        out = np.zeros(8)
        for ch in range(2):
            x0 = wheel_x[ch]
            lo = max(0.0, BUMP_START - x0)
            hi = min(self.lengths[ch], BUMP_END - x0)
            if hi <= lo:
                continue

            def integrand(xi, ch=ch, x0=x0):
                return scipy.linalg.expm(self.Acl.T * xi / speed) @ pe[:, ch] * float(road_slope(x0 + xi))

            val, _ = scipy.integrate.quad_vec(integrand, lo, hi, epsabs=0.0, epsrel=1e-12)
            out += val
        return -(self.rinv_bt @ out)


# ----------------------------------------------------------------------------- simulation

@dataclasses.dataclass
class Solution:
    t: np.ndarray
    outputs: dict  # name -> array on self.t
    breakpoints: list
    saturation_events: int
    lqr: Lqr | None
    heave_energy: float  # int_0^T ddz^2 dt (exact, integrated as an extra state)

    def peak(self, name):
        return float(np.max(np.abs(self.outputs[name])))

    def rms(self, name):
        return float(np.sqrt(np.mean(self.outputs[name] ** 2)))


OUTPUT_NAMES = (
    "body_heave_acceleration", "body_pitch_acceleration",
    "wheel_displacement_front", "wheel_displacement_rear",
    "suspension_deflection_front", "suspension_deflection_rear",
    "body_heave", "body_pitch", "actuator_force_front", "actuator_force_rear",
    "road_height_front", "road_height_rear",
)


# Integration state: the 8 mechanical states, int z''^2 dt, then (comfort=True) the 8 Wk filter
# states, int a_w^2 dt and int a_w^4 dt.
ENERGY = 8
WK = slice(9, 17)
WK_ENERGY, WK_DOSE = 17, 18

# Outputs whose value at an instant sees the road slope directly (ct * dzr in the tire force):
# at a table knot, or at a bump edge, the slope jumps and either one-sided value is right.
ROAD_RATE_OUTPUTS = ("tire_force_front", "tire_force_rear", "tire_load_front", "tire_load_rear")


@dataclasses.dataclass
class Trajectory:
    """The dense solution of one `Simulator.integrate`: the pieces between restarts."""

    sim: "Simulator"
    pieces: list  # (ta, tb, dense output valid on [ta, tb])
    final: np.ndarray  # integration state at t_end
    t_end: float
    breakpoints: list
    switches: int  # force-law switches located (saturation, damper regime)

    def states(self, t):
        """Integration states at the ascending instants t, shape (n_states, len(t))."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((self.final.size, t.size))
        k = 0
        for ta, tb, dense in self.pieces:
            stop = int(np.searchsorted(t, tb + 1e-13, side="right"))
            if stop > k:
                out[:, k:stop] = dense(np.clip(t[k:stop], ta, tb))
                k = stop
        assert k == t.size, (k, t.size)
        return out

    def sample(self, t):
        """(outputs, other-side outputs) at the instants t; see `Simulator.outputs`."""
        return self.sim.outputs(np.asarray(t, dtype=float), self.states(t))

    def final_comfort(self):
        """The three running comfort figures at t_end (DESIGN 3.4), exact integrals of the ODE."""
        x = self.final
        figures = {"rms_heave_acceleration": math.sqrt(x[ENERGY] / self.t_end)}
        if self.sim.comfort:
            figures["weighted_rms_heave_acceleration"] = math.sqrt(x[WK_ENERGY] / self.t_end)
            figures["vibration_dose_value"] = x[WK_DOSE] ** 0.25
        return figures


class Simulator:
    RTOL = 1e-10
    ATOL = 1e-13

    def __init__(self, mode, speed, params: Params = Params(), comfort=False):
        self.mode, self.speed, self.p = mode, float(speed), params
        self.plant = Plant(params)
        self.lqr = Lqr(params) if mode in (SELF_TUNING, SEMI_ACTIVE) else None
        self.wheelbase = params.cg_to_front_axle + params.cg_to_rear_axle
        self.comfort = comfort
        self.wk = wk_state_space() if comfort else None
        self._memo = (None, None, None)
        self._linear = self._linear_maps()

    def wheel_x(self, t):
        """Front and rear wheel positions on the road (m); t scalar or (N,) gives (2,) or (2, N)."""
        xf = self.p.start_position + self.speed * t
        return np.array([xf, xf - self.wheelbase])

    def control(self, t, x, zr):
        """Unsaturated demand and applied force (N); x (8,) or (8, N) at t scalar or (N,)."""
        demand, saturated, _ = self._force_terms(t, x, zr)
        if self.mode == SEMI_ACTIVE:
            return demand, np.clip(saturated, *self._damper_interval(x))
        return demand, saturated

    def _force_terms(self, t, x, zr):
        """(demand, demand clamped to the actuator limit, corner velocities v)."""
        v = self.plant.corner_velocity(x)
        if self.lqr is None:
            zero = np.zeros_like(v)
            return zero, zero, v
        xr = self.plant.relative_state(x, zr)
        demand = -self.lqr.K @ xr + self.lqr.preview_ff(self.wheel_x(t), self.speed)
        lim = self.p.actuator_force_limit
        return demand, np.clip(demand, -lim, lim), v

    def _damper_interval(self, x):
        """The forces a damper with damping_min <= c <= damping_max can give: -c v."""
        v = self.plant.corner_velocity(x)
        soft, hard = -self.p.damping_min * v, -self.p.damping_max * v
        return np.minimum(soft, hard), np.maximum(soft, hard)

    def _terms(self, t, x):
        """Memoised (zr, dzr, demand, saturated, v, u) at (t, x) for the integrator.

        solve_ivp calls every event function and then the right-hand side at the same point, and
        Python's per-call cost dominates, so this scalar path uses the linear maps of `_linear`
        (exactly the verbatim functions, probed) and scalar road arithmetic."""
        x = x[:8]
        key = x.tobytes()
        if self._memo[0] == t and self._memo[1] == key:
            return self._memo[2]
        lin = self._linear
        xf = self.p.start_position + self.speed * t
        road = [_road_point(xf), _road_point(xf - self.wheelbase)]
        zr = np.array([road[0][0], road[1][0]])
        dzr = self.speed * np.array([road[0][1], road[1][1]])
        v = lin["corner_velocity"] @ x
        if self.lqr is None:
            demand = saturated = u = np.zeros(2)
        else:
            xf_rear = xf - self.wheelbase
            demand = (lin["demand_x"] @ x + lin["demand_zr"] @ zr
                      + self.lqr.preview_ff(np.array([xf, xf_rear]), self.speed))
            lim = self.p.actuator_force_limit
            # (minimum/maximum: np.clip costs several times more per call on 2 elements)
            saturated = np.minimum(np.maximum(demand, -lim), lim)
            u = saturated
            if self.mode == SEMI_ACTIVE:
                soft, hard = -self.p.damping_min * v, -self.p.damping_max * v
                u = np.minimum(np.maximum(saturated, np.minimum(soft, hard)), np.maximum(soft, hard))
        terms = (zr, dzr, demand, saturated, v, u)
        self._memo = (t, key, terms)
        return terms

    def _linear_maps(self):
        """The plant's and controller's linear maps, probed column by column from the verbatim
        functions (all are linear with no constant term, so the probes are exact)."""
        def probe(f, n):
            return np.array([np.atleast_1d(f(e)) for e in np.eye(n)]).T
        plant = self.plant
        maps = {
            "accelerations": probe(lambda e: np.array(plant.accelerations(e[:8], e[8:10], e[10:12], e[12:14])), 14),
            "corner_velocity": probe(plant.corner_velocity, 8),
        }
        if self.lqr is not None:
            relative = probe(lambda e: plant.relative_state(e[:8], e[8:10]), 10)
            maps["demand_x"] = -self.lqr.K @ relative[:, :8]
            maps["demand_zr"] = -self.lqr.K @ relative[:, 8:]
        return maps

    def _eval(self, t, x):
        zr, dzr, demand, _, _, u = self._terms(t, x)
        acc = self._linear["accelerations"] @ np.concatenate([x[:8], u, zr, dzr])
        return acc, demand, u, zr

    def _rhs(self, t, x):
        acc, _, _, _ = self._eval(t, x)
        rates = [x[4:8], acc, [acc[0] ** 2]]
        if self.comfort:
            a, b, c, d = self.wk
            xw = x[WK]
            aw = c @ xw + d * acc[0]
            rates += [a @ xw + b * acc[0], [aw ** 2, aw ** 4]]
        return np.concatenate(rates)

    def breakpoints(self, t_end):
        """Instants where y or y' seen by a wheel or by the preview point is not smooth."""
        if self.speed <= 0:
            return []
        pts = set()
        offsets = [0.0, -self.wheelbase]  # wheels relative to the front wheel
        if self.lqr is not None:
            offsets.append(self.p.preview_distance)  # preview point (both channels)
        for off in offsets:
            for edge in (BUMP_START, BUMP_END):
                t = (edge - off - self.p.start_position) / self.speed
                if 0.0 < t < t_end:
                    pts.add(round(t, 15))
        return sorted(pts)

    def _switch_events(self):
        """Functions whose zeros are the kinks of the force law; solve_ivp restarts at each.

        Saturation: demand_i = +-limit. Semi-active (the clip of the saturated demand s_i to the
        interval between -damping_min v_i and -damping_max v_i): s_i = -damping_min v_i,
        s_i = -damping_max v_i, and v_i = 0 where the interval flips over."""
        if self.lqr is None:
            return []
        lim = self.p.actuator_force_limit
        laws = [lambda terms: terms[2] - lim, lambda terms: terms[2] + lim]
        if self.mode == SEMI_ACTIVE:
            c_min, c_max = self.p.damping_min, self.p.damping_max
            laws += [lambda terms: terms[3] + c_min * terms[4],
                     lambda terms: terms[3] + c_max * terms[4],
                     lambda terms: terms[4]]
        events = []
        for law in laws:
            for i in range(2):
                def ev(t, x, law=law, i=i):
                    value = float(law(self._terms(t, x))[i])
                    # Identically zero (v = 0 while the car stands still before the bump) is not
                    # a crossing: report it positive, or solve_ivp would stop at every step.
                    return value if value != 0.0 else 1e-300
                ev.terminal = True
                events.append(ev)
        return events

    def integrate(self, t_end=5.0):
        """Integrate from rest to t_end, restarting at every breakpoint and force-law switch."""
        bps = self.breakpoints(t_end)
        edges = [0.0] + bps + [t_end]
        events = self._switch_events()
        x = np.zeros(WK_DOSE + 1 if self.comfort else ENERGY + 1)
        pieces = []
        switches = 0
        for t0, t1 in zip(edges[:-1], edges[1:]):
            ta = t0
            while ta < t1 - 1e-14:
                sol = self._solve(ta, t1, x, events)
                tb = float(sol.t[-1])
                if sol.status == 1 and tb <= ta + 1e-12:
                    # The switch just restarted at, seen again (its function is ~0 there, on
                    # either side): integrate a 1 ns sliver past it without events instead.
                    tb = min(t1, ta + 1e-9)
                    sol = self._solve(ta, tb, x, None)
                elif sol.status == 1:
                    switches += 1
                pieces.append((ta, tb, sol.sol))
                x = sol.y[:, -1].copy()
                ta = tb
        return Trajectory(self, pieces, x, t_end, bps, switches)

    def _solve(self, ta, tb, x, events):
        sol = scipy.integrate.solve_ivp(
            self._rhs, (ta, tb), x, method="DOP853", rtol=self.RTOL, atol=self.ATOL,
            dense_output=True, events=events or None)
        if sol.status < 0:
            raise RuntimeError(sol.message)
        return sol

    def outputs(self, t, states):
        """The FMU's outputs (DESIGN 3.5) at the instants t (N,) from the states there.

        Returns (outputs, other_side): other_side holds ROAD_RATE_OUTPUTS with the table slope
        just behind each wheel instead of just ahead; the two differ only within 1 nm of a
        table knot or bump edge, where the slope, and so the output, jumps.
        """
        x = states[:8]
        wx = self.wheel_x(t)
        zr = road_height(wx)  # the road the dynamics integrate
        dzr = self.speed * road_slope(wx)
        _, u = self.control(t, x, zr)
        ddz, ddth, _, _ = self.plant.accelerations(x, u, zr, dzr)
        zs = x[0] + self.plant.arm[:, None] * x[1]
        zr_table = table_height(wx)  # the road the FMU reports and feeds through
        with np.errstate(divide="ignore", invalid="ignore"):
            elapsed = np.where(t > 0, t, np.inf)
        out = {
            "body_heave": x[0], "body_pitch": x[1],
            "body_heave_velocity": x[4], "body_pitch_rate": x[5],
            "wheel_displacement_front": x[2], "wheel_displacement_rear": x[3],
            "wheel_velocity_front": x[6], "wheel_velocity_rear": x[7],
            "body_heave_acceleration": ddz, "body_pitch_acceleration": ddth,
            "suspension_deflection_front": zs[0] - x[2], "suspension_deflection_rear": zs[1] - x[3],
            "tire_deflection_front": x[2] - zr_table[0], "tire_deflection_rear": x[3] - zr_table[1],
            "actuator_force_front": u[0], "actuator_force_rear": u[1],
            "road_height_front": zr_table[0], "road_height_rear": zr_table[1],
            "distance_travelled": self.speed * t,
            "rms_heave_acceleration": np.sqrt(np.maximum(states[ENERGY], 0.0) / elapsed),
        }
        static = self.plant.static_tire_loads()
        other = {}
        for ahead, dest in ((1e-9, out), (-1e-9, other)):
            force = self.plant.tire_force(x, zr_table, self.speed * table_slope(wx + ahead))
            for i, corner in enumerate(("front", "rear")):
                dest[f"tire_force_{corner}"] = force[i]
                dest[f"tire_load_{corner}"] = static[i] + force[i]
        if self.comfort:
            a, b, c, d = self.wk
            out["weighted_heave_acceleration"] = c @ states[WK] + d * ddz
            # (max with 0: the dense output of an integral that starts at 0 may dip by rounding)
            out["weighted_rms_heave_acceleration"] = np.sqrt(np.maximum(states[WK_ENERGY], 0.0) / elapsed)
            out["vibration_dose_value"] = np.maximum(states[WK_DOSE], 0.0) ** 0.25
        return out, other

    def run(self, t_end=5.0, dt=1e-3):
        n = int(round(t_end / dt))
        t_grid = np.linspace(0.0, t_end, n + 1)
        traj = self.integrate(t_end)
        states = traj.states(t_grid)
        out = {name: np.zeros(t_grid.size) for name in OUTPUT_NAMES}
        for j, t in enumerate(t_grid):
            xs = states[:8, j]
            acc, _, u, zr = self._eval(t, xs)
            zs = xs[0] + self.plant.arm * xs[1]
            out["body_heave_acceleration"][j] = acc[0]
            out["body_pitch_acceleration"][j] = acc[1]
            out["wheel_displacement_front"][j] = xs[2]
            out["wheel_displacement_rear"][j] = xs[3]
            out["suspension_deflection_front"][j] = zs[0] - xs[2]
            out["suspension_deflection_rear"][j] = zs[1] - xs[3]
            out["body_heave"][j] = xs[0]
            out["body_pitch"][j] = xs[1]
            out["actuator_force_front"][j] = u[0]
            out["actuator_force_rear"][j] = u[1]
            out["road_height_front"][j] = zr[0]
            out["road_height_rear"][j] = zr[1]
        return Solution(t_grid, out, traj.breakpoints, traj.switches, self.lqr, float(traj.final[ENERGY]))


@functools.lru_cache(maxsize=None)
def reference(mode, speed_kmh, dt=1e-3, t_end=5.0):
    """Cached reference solution for (mode, speed in km/h) on a grid of step dt."""
    return Simulator(mode, speed_kmh / 3.6).run(t_end=t_end, dt=dt)


if __name__ == "__main__":  # quick look: python tests/python/reference.py
    import time
    for mode in (PASSIVE, SELF_TUNING):
        for kmh in (20, 40, 80):
            t0 = time.time()
            s = reference(mode, kmh)
            print(f"mode={mode} {kmh:3d} km/h  peak zdd={s.peak('body_heave_acceleration'):.5f} "
                  f"rms zdd={s.rms('body_heave_acceleration'):.5f} "
                  f"peak thdd={s.peak('body_pitch_acceleration'):.5f} "
                  f"zu1={s.peak('wheel_displacement_front'):.5f} zu2={s.peak('wheel_displacement_rear'):.5f} "
                  f"d1={s.peak('suspension_deflection_front'):.5f} d2={s.peak('suspension_deflection_rear'):.5f} "
                  f"u1={s.peak('actuator_force_front'):.1f} u2={s.peak('actuator_force_rear'):.1f} "
                  f"sat={s.saturation_events} ({time.time() - t0:.1f}s)")
