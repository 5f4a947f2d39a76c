"""Self-checks of the independent reference model (no FMU needed).

These make the reference trustworthy before it is used to judge the FMU: the hand-derived
relative-state model matches the absolute equations, the Riccati solution satisfies the CARE,
the closed-form preview integral matches brute-force quadrature, and the integrator has
converged.
"""

import numpy as np
import pytest

import reference as r


def test_relative_model_matches_absolute_equations():
    """xr' from A xr + B u + E dzr equals xr' obtained from the absolute equations (DESIGN 3.1)."""
    plant = r.Plant(r.Params())
    a, b, e = plant.relative_model()
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.normal(scale=0.05, size=8)
        zr, dzr, u = rng.normal(scale=0.05, size=2), rng.normal(scale=0.5, size=2), rng.normal(scale=1e3, size=2)
        acc = np.array(plant.accelerations(x, u, zr, dzr))
        xdot = np.concatenate([x[4:8], acc])
        # xr = M x - [0,0,zr1,zr2,0,...]  ->  xr' = M x' - [0,0,dzr1,dzr2,0,...]
        eps = 1.0
        xr_dot_abs = (plant.relative_state(x + eps * xdot, zr + eps * dzr) - plant.relative_state(x, zr)) / eps
        xr_dot_lin = a @ plant.relative_state(x, zr) + b @ u + e @ dzr
        # relative_state is affine, so the finite difference is exact up to rounding (1e-12 rel).
        np.testing.assert_allclose(xr_dot_lin, xr_dot_abs, rtol=1e-10, atol=1e-9)


def test_lqr_solves_care_and_is_stabilising():
    lqr = r.Lqr(r.Params())
    # CARE residual relative to |Q|: scipy's solver reaches ~1e-13; 1e-9 leaves margin.
    assert np.linalg.norm(lqr.care_residual) <= 1e-9 * np.linalg.norm(lqr.q)
    assert np.all(np.linalg.eigvals(lqr.Acl).real < 0)
    # R, Q of the design are symmetric positive (semi)definite as the cost requires
    assert np.all(np.linalg.eigvalsh(lqr.r) > 0)
    assert np.min(np.linalg.eigvalsh(lqr.q - lqr.n @ np.linalg.solve(lqr.r, lqr.n.T))) > -1e-9 * np.abs(lqr.q).max()


@pytest.mark.parametrize("kmh", [20, 40, 80])
def test_closed_form_preview_matches_quadrature(kmh):
    """The eigen-decomposition closed form of the preview integral vs quad_vec + expm."""
    sim = r.Simulator(r.SELF_TUNING, kmh / 3.6)
    lqr = sim.lqr
    times = np.linspace(0.0, 5.5 / sim.speed, 12)
    worst = 0.0
    scale = 0.0
    for t in times:
        a = lqr.preview_ff(sim.wheel_x(t), sim.speed)
        b = lqr.preview_ff_quadrature(sim.wheel_x(t), sim.speed)
        worst = max(worst, np.abs(a - b).max())
        scale = max(scale, np.abs(b).max())
    assert scale > 100.0  # the preview does act (hundreds of N) while the bump is in view
    # measured ~1e-14 relative; eigenvector conditioning (~60) x eps allows << 1e-8.
    assert worst <= 1e-8 * scale


def test_preview_vanishes_without_bump_in_view():
    sim = r.Simulator(r.SELF_TUNING, 40 / 3.6)
    # front wheel at 1.7 m, rear at -1.0 m: rear preview [-1.0, 2.7] still sees the bump
    assert np.abs(sim.lqr.preview_ff(np.array([1.7, -1.0]), sim.speed)).max() > 1.0
    # both wheels past the bump: nothing ahead
    assert np.all(sim.lqr.preview_ff(np.array([5.0, 2.3]), sim.speed) == 0.0)


def test_breakpoints_are_the_bump_edges():
    v = 40 / 3.6
    sim = r.Simulator(r.SELF_TUNING, v)
    np.testing.assert_allclose(sim.breakpoints(5.0), sorted([0.6 / v, 1.0 / v, 1.6 / v, 3.7 / v, 4.3 / v]),
                               rtol=1e-14)


def test_integration_converged():
    """Tightening the tolerances 100x changes the peaks by < 1e-7 relative."""
    base = r.reference(r.SELF_TUNING, 40)
    sim = r.Simulator(r.SELF_TUNING, 40 / 3.6)
    sim.RTOL, sim.ATOL = 1e-12, 1e-15
    fine = sim.run(t_end=5.0, dt=1e-3)
    for name in ("body_heave_acceleration", "body_pitch_acceleration", "suspension_deflection_front",
                 "suspension_deflection_rear", "wheel_displacement_front", "wheel_displacement_rear"):
        assert abs(base.peak(name) - fine.peak(name)) <= 1e-7 * fine.peak(name), name
        np.testing.assert_allclose(base.outputs[name], fine.outputs[name], rtol=0, atol=1e-7 * fine.peak(name))


def test_passive_reference_physics():
    """Physical sanity of the reference: the road is followed and the car settles."""
    s = r.reference(r.PASSIVE, 40)
    v = 40 / 3.6
    np.testing.assert_allclose(s.outputs["road_height_front"], r.road_height(v * s.t), atol=0)
    # The free response after the rear wheel leaves the bump (t = 4.3 m / V = 0.39 s) decays at
    # least as fast as the slowest open-loop mode: over the last second (t >= 4 s) the envelope
    # is below exp(sigma_slow * (4 - 0.39)) of the peak (sigma_slow = -0.32 1/s -> 0.31);
    # measured 0.16 for the body heave, 0.28 for pitch, far less for the wheels.
    a, _, _ = r.Plant(r.Params()).relative_model()
    sigma_slow = np.max(np.linalg.eigvals(a).real)
    assert sigma_slow < 0
    bound = np.exp(sigma_slow * (4.0 - 4.3 / v))
    for name in ("body_heave", "body_pitch", "wheel_displacement_front", "suspension_deflection_rear"):
        late = np.abs(s.outputs[name][s.t >= 4.0]).max()
        assert late < bound * s.peak(name), name


@pytest.mark.parametrize("mode", [r.PASSIVE, r.SEMI_ACTIVE, r.SELF_TUNING])
def test_integrator_path_matches_the_verbatim_equations(mode):
    """The integrator's fast scalar path (linear maps probed from the equations, scalar road)
    gives the same accelerations and forces as the vectorised verbatim path used for sampling,
    at random states and instants while the bump is in view (rounding only: 1e-12)."""
    sim = r.Simulator(mode, 40 / 3.6, comfort=True)
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0.0, 0.45, 40))
    states = np.zeros((r.WK_DOSE + 1, t.size))
    states[:8] = rng.normal(scale=[0.02, 0.01, 0.01, 0.01, 0.2, 0.1, 0.5, 0.5], size=(t.size, 8)).T
    out, _ = sim.outputs(t, states)
    for j in range(t.size):
        acc, _, u, _ = sim._eval(t[j], states[:, j])
        assert acc[0] == pytest.approx(out["body_heave_acceleration"][j], rel=1e-12, abs=1e-12)
        assert acc[1] == pytest.approx(out["body_pitch_acceleration"][j], rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(u, [out["actuator_force_front"][j], out["actuator_force_rear"][j]],
                                   rtol=1e-12, atol=1e-9)


def test_semi_active_projection_is_the_design_law():
    """DESIGN 3.3: u = -c v with c = -s/v clamped to [damping_min, damping_max]; the reference
    writes it as a clip of s between -damping_min v and -damping_max v (no division)."""
    p = r.Params()
    sim = r.Simulator(r.SEMI_ACTIVE, 40 / 3.6, p)
    rng = np.random.default_rng(3)
    x = rng.normal(scale=0.3, size=(8, 500))
    s = rng.normal(scale=2000.0, size=(2, 500))
    v = sim.plant.corner_velocity(x)
    u = np.clip(s, *sim._damper_interval(x))
    c = np.clip(-s / v, p.damping_min, p.damping_max)
    np.testing.assert_allclose(u, -c * v, rtol=1e-12, atol=1e-9)
    assert np.all(u * v <= 0.0)  # it only dissipates


def test_wk_state_space_reproduces_the_iso_table():
    """ISO 2631-1 Table 3 Wk factors (three significant figures: 0.2 %)."""
    a, b, c, d = r.wk_state_space()
    table = {0.5: 0.418, 1: 0.482, 2: 0.531, 4: 0.967, 6.3: 1.054, 8: 1.036, 16: 0.768, 31.5: 0.405}
    gains = [abs(c @ np.linalg.solve(2j * np.pi * f * np.eye(a.shape[0]) - a, b) + d) for f in table]
    np.testing.assert_allclose(gains, list(table.values()), rtol=2e-3)


def test_table_road_is_the_design_table():
    """DESIGN 3.2: the formula sampled every 1 mm, linearly interpolated, slope of the segment."""
    x = r.TABLE_X[:-1] + 0.4e-3
    np.testing.assert_allclose(r.table_slope(x), np.diff(r.TABLE_Y) / 1e-3, rtol=1e-9)
    # chord vs formula: <= h^2/8 max|y''| = 3.4e-7 m (measured 3.43e-7)
    fine = np.linspace(0.9, 1.7, 80001)
    assert np.max(np.abs(r.table_height(fine) - r.road_height(fine))) <= 3.5e-7
    assert r.table_slope(np.array([0.99, 1.61]))[0] == 0.0 == r.table_slope(np.array([1.61]))[0]
