"""ISO 8608 random roads generated in the FMU (road_profile = 2, issue 10).

1. The road itself: its displacement PSD by Welch against Gd(n) = Gd(n0)·(n/n0)^(−w) per
   class, the waviness by a log-log fit, and the seed (same seed, same bits; other seed,
   other road). The road is read through the FMU's road_height_front output on its 0.05 m
   grid (a Model Exchange instance whose travelled distance is set to each grid point).
2. Ride comfort in the frequency domain: the half-car's transfer function from one road track
   (rear wheel (L1+L2)/V later) to body heave acceleration, built here from M, C, K written
   anew from DESIGN §3.1, times ISO 2631-1 Wk written here (Annex A), integrated against the
   road's temporal PSD G(f) = Gd(f/V)/V; checked against the FMU's time-domain
   weighted_rms_heave_acceleration at the end of long passive runs, classes A–D at 40, 80 and
   120 km/h. The table is printed and written to target/random_road_comfort.csv
   (HALFCAR_ROAD_COMFORT_CSV overrides the path).
"""

from __future__ import annotations

import csv
import os
import pathlib

import numpy as np
import pytest
import scipy.signal as sg

from ctypes import POINTER

import fmpy
from fmpy.fmi2 import FMU2Model, fmi2Real

from fmu_helpers import FIGURES

GD0 = {1: 16e-6, 2: 64e-6, 3: 256e-6, 4: 1024e-6, 5: 4096e-6, 6: 16384e-6, 7: 65536e-6,
       8: 262144e-6}  # ISO 8608 Table 1 geometric means, m^3
N0 = 0.1  # cycle/m
BAND = (0.011, 2.83)  # cycle/m
DX = 0.05  # m, the FMU's road grid
WORKSPACE = pathlib.Path(__file__).resolve().parents[2]


def gd(n, cls, w=2.0):
    return GD0[cls] * (n / N0) ** (-w)


# ----------------------------------------------------------------------------- the road

PSD_LENGTH = 3000.0  # m
NPERSEG = 4096  # 204.8 m segments: 0.00488 cycle/m resolution


def _road(unzipped, md, vr, cls, seed, waviness=2.0, length=PSD_LENGTH):
    """Grid heights under the front wheel, m: a Model Exchange instance with its travelled
    distance set to each grid point in turn, so no car is driven over the road (a linear
    car on class H would leave its small-angle model)."""
    fmu = FMU2Model(guid=md.guid, unzipDirectory=str(unzipped),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="road")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.setInteger([vr["damper_mode"], vr["road_profile"], vr["road_class"], vr["road_seed"]],
                       [1, 2, cls, seed])
        fmu.setReal([vr["road_length"], vr["road_waviness"]], [length, waviness])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        while fmu.newDiscreteStates()[0]:
            pass
        fmu.enterContinuousTimeMode()
        x = np.zeros(20)
        px = x.ctypes.data_as(POINTER(fmi2Real))
        heights = np.empty(int(round(length / DX)) + 1)
        road_vr = [vr["road_height_front"]]
        for k in range(len(heights)):
            x[8] = k * DX
            fmu.setContinuousStates(px, len(x))
            heights[k] = fmu.getReal(road_vr)[0]
        fmu.terminate()
    finally:
        fmu.freeInstance()
        fmu.freeLibrary()
    return heights


_ROADS = {}


def road(unzipped, md, vr, cls, seed=None, waviness=2.0):
    """The road of `cls`; its own seed per class by default, so the classes are independent
    samples (with one seed they would be one road scaled)."""
    seed = cls if seed is None else seed
    key = (cls, seed, waviness)
    if key not in _ROADS:
        _ROADS[key] = _road(unzipped, md, vr, cls, seed, waviness)
    return _ROADS[key]


def _welch(h):
    n, p = sg.welch(h, fs=1 / DX, window="hann", nperseg=NPERSEG, noverlap=NPERSEG // 2,
                    detrend="constant", scaling="density")
    return n, p


def _octaves():
    """Octave bands inside the ISO band, away from its edges (window leakage, band limits)."""
    lo = 0.022
    while lo * 2 <= 2.0:
        yield lo, lo * 2
        lo *= 2
    yield lo, 2.75


@pytest.mark.parametrize("cls", [1, 2, 3, 4, 5, 6, 7, 8], ids=list("ABCDEFGH"))
def test_road_psd_matches_iso8608_per_octave(unzipped, model_description, vr, cls):
    """Welch with K = 2·L/nperseg − 1 half-overlapping Hann segments: each bin is χ² with
    ≈ 2K·0.95 degrees of freedom (Hann at 50 % overlap), relative std 1/√(0.95K) ≈ 0.19 at
    K = 28. An octave band of M bins averages ≈ M/2 independent bins (adjacent Hann bins are
    correlated), so its mean ratio measured/Gd has relative std ≈ 1/√(0.95K·M/2), and the
    band is checked within 4 of those std plus 3 % for the slope of Gd across a bin and the
    Hann leakage of a steep spectrum. The random-phase road (fixed line amplitudes) has less
    spread than a Gaussian road, so the bound is conservative."""
    h = road(unzipped, model_description, vr, cls)
    n, p = _welch(h)
    k = 2 * len(h) // NPERSEG - 1
    rows = []
    for lo, hi in _octaves():
        sel = (n >= lo) & (n < hi)
        m = int(sel.sum())
        ratio = float(np.mean(p[sel] / gd(n[sel], cls)))
        tol = 4 / np.sqrt(0.95 * k * m / 2) + 0.03
        rows.append((lo, hi, m, ratio, tol))
    bad = [r for r in rows if abs(r[3] - 1) > r[4]]
    table = "\n".join(f"  {lo:.3f}-{hi:.3f} c/m: {m:3d} bins, ratio {ratio:.3f} ± {tol:.3f}"
                      for lo, hi, m, ratio, tol in rows)
    FIGURES.append(f"ISO 8608 class {'ABCDEFGH'[cls - 1]} Welch/Gd per octave:\n{table}")
    assert not bad, table


@pytest.mark.parametrize("waviness", [2.0, 2.5])
def test_waviness_by_log_log_fit(unzipped, model_description, vr, waviness):
    """Least squares of ln P on ln n over 0.02–2 cycle/m: ln P of a χ²(2K) bin has std
    ≈ 1/√K (0.19), so over N ≈ 400 bins spread over σ(ln n) ≈ 1.2 the slope has std
    ≈ 0.19/(√400·1.2) ≈ 0.008 (more with the correlation of adjacent bins); 0.05 is ≥ 4 std."""
    h = road(unzipped, model_description, vr, 3, waviness=waviness)
    n, p = _welch(h)
    sel = (n >= 0.02) & (n <= 2.0)
    slope, _ = np.polyfit(np.log(n[sel]), np.log(p[sel]), 1)
    FIGURES.append(f"ISO 8608 waviness {waviness}: fitted {-slope:.3f}")
    assert abs(-slope - waviness) < 0.05, -slope


def test_same_seed_same_road_other_seed_other_road(unzipped, model_description, vr):
    md = model_description
    a = road(unzipped, md, vr, 3, seed=1)
    b = _road(unzipped, md, vr, 3, 1)
    c = road(unzipped, md, vr, 3, seed=2)
    assert np.array_equal(a, b), "the same seed must give the same bits"
    assert np.mean(a == c) < 0.01, "another seed must give another road"
    # Not merely shifted or scaled: the two roads are uncorrelated. Their slopes are: the
    # slope spectrum n²·Gd is flat over 0.011–2.83 cycle/m, so 3 km hold ≈ 8500 independent
    # lines and the sample correlation has std ≈ 0.011 (the heights, dominated by the ~60
    # longest waves, would scatter by 0.13); 0.06 is 5 std.
    assert abs(np.corrcoef(np.diff(a), np.diff(c))[0, 1]) < 0.06


# ----------------------------------------------------------------------------- comfort


def half_car_mck(p=None):
    """M, C, K of q = [z, θ, zu1, zu2] and the road input matrices, from DESIGN §3.1:
    suspension deflection d_i = z + a_i·θ − zu_i (a = [L1, −L2]), tire force kt_i·(zr_i − zu_i)
    + ct_i·(żr_i − żu_i)."""
    p = p or dict(ms=1700.0, inertia=2704.0, mu=(100.0, 80.0), ks=(30000.0, 20000.0),
                  cs=(750.0, 750.0), kt=(200000.0, 200000.0), ct=(125.0, 125.0), l1=1.6, l2=1.1)
    a = (p["l1"], -p["l2"])
    m = np.diag([p["ms"], p["inertia"], p["mu"][0], p["mu"][1]])

    def matrix(spring, tire):
        k = np.zeros((4, 4))
        for i in range(2):
            # d_i = g·q with g = [1, a_i, −e_i]: the spring's energy ½·k·d² gives k·g gᵀ.
            g = np.zeros(4)
            g[0], g[1], g[2 + i] = 1.0, a[i], -1.0
            k += spring[i] * np.outer(g, g)
            k[2 + i, 2 + i] += tire[i]
        return k

    stiffness = matrix(p["ks"], p["kt"])
    damping = matrix(p["cs"], p["ct"])
    road_k = np.zeros((4, 2))
    road_c = np.zeros((4, 2))
    for i in range(2):
        road_k[2 + i, i] = p["kt"][i]
        road_c[2 + i, i] = p["ct"][i]
    return m, damping, stiffness, road_k, road_c, p["l1"] + p["l2"]


def wk_gain(f):
    """|Wk(j2πf)| of ISO 2631-1 Annex A (Hh·Hl·Ht·Hs), written here."""
    s = 2j * np.pi * np.asarray(f, dtype=float)
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * x for x in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q1 = q2 = 1 / np.sqrt(2)
    q4, q5, q6 = 0.63, 0.91, 0.91
    hh = s ** 2 / (s ** 2 + w1 / q1 * s + w1 ** 2)
    hl = w2 ** 2 / (s ** 2 + w2 / q2 * s + w2 ** 2)
    ht = (1 + s / w3) / (1 + s / (q4 * w4) + (s / w4) ** 2)
    hs = (1 + s / (q5 * w5) + (s / w5) ** 2) / (1 + s / (q6 * w6) + (s / w6) ** 2) * (w5 / w6) ** 2
    return np.abs(hh * hl * ht * hs)


def test_own_wk_reproduces_the_iso_table():
    """ISO 2631-1 Table 3 factors (three figures: 0.2 %)."""
    table = {0.5: 0.418, 1: 0.482, 2: 0.531, 4: 0.967, 6.3: 1.054, 8: 1.036, 16: 0.768, 31.5: 0.405}
    np.testing.assert_allclose(wk_gain(list(table)), list(table.values()), rtol=2e-3)


def heave_acceleration_response(f, speed):
    """|H(f)|: body heave acceleration per unit road height of one track, the rear wheel
    seeing it (L1+L2)/V later: H = −ω²·[(K − ω²M + jωC)⁻¹·(Kr + jωCr)·[1, e^{−jωL/V}]]_z."""
    m, c, k, rk, rc, wheelbase = half_car_mck()
    out = np.empty(len(f))
    for i, fi in enumerate(f):
        w = 2 * np.pi * fi
        dyn = k - w ** 2 * m + 1j * w * c
        force = (rk + 1j * w * rc) @ np.array([1.0, np.exp(-1j * w * wheelbase / speed)])
        q = np.linalg.solve(dyn, force)
        out[i] = abs(-w ** 2 * q[0])
    return out


def predicted_weighted_rms(cls, speed):
    """σ(a_w) = √∫|H·Wk|²·G(f) df, G(f) = Gd(f/V)/V on f ∈ V·[0.011, 2.83] Hz, and the
    equivalent bandwidth B = (∫S df)²/∫S² df of S = |H·Wk|²·G. The FMU's road is linear
    between 0.05 m samples, which multiplies Gd by sinc⁴(n·Δx) (2 % at 1 cycle/m); the
    prediction includes that factor (images of the sampling lie above 17 cycle/m, ≥ 190 Hz at
    40 km/h, where the car does not respond)."""
    f = np.geomspace(BAND[0] * speed, BAND[1] * speed, 20000)
    n = f / speed
    g = gd(n, cls) / speed * np.sinc(n * DX) ** 4
    s = (heave_acceleration_response(f, speed) * wk_gain(f)) ** 2 * g
    var = np.trapezoid(s, f)
    bandwidth = var ** 2 / np.trapezoid(s ** 2, f)
    return float(np.sqrt(var)), float(bandwidth)


COMFORT_TIME = 1500.0  # s of driving per run (a road of V·T + 1 m)
COMFORT_STEP = 0.05  # s communication step (the FMU substeps at COMFORT_SUBSTEP inside)
# RK4 substep, s: the CI-time budget. Its local error on the fastest mode that matters (wheel
# hop, ≈ 10 Hz: ωh = 0.063) is (ωh)⁵/120 ≈ 1e-8 of the amplitude per step, and Wk's 100 Hz
# band limit (ωh = 0.63) only attenuates content the car barely has there; the comparison
# below shows the effect stays far inside the statistical tolerance.
COMFORT_SUBSTEP = 1e-3
SPEEDS_KMH = (40, 80, 120)
CLASSES = (1, 2, 3, 4)


def measured_weighted_rms(unzipped, cls, speed, duration=COMFORT_TIME):
    """The FMU's own integral: weighted_rms_heave_acceleration = √(∫a_w² dt / T) at the end of
    the road (the car stops 1 m before its end)."""
    stop = COMFORT_STEP * np.floor(duration / COMFORT_STEP)
    length = speed * stop + 1.0
    r = fmpy.simulate_fmu(str(unzipped), fmi_type="CoSimulation", start_time=0.0, stop_time=stop,
                          output_interval=COMFORT_STEP,
                          output=["weighted_rms_heave_acceleration"],
                          start_values={"damper_mode": 1, "vehicle_speed": speed,
                                        "road_profile": 2, "road_class": cls,
                                        "road_seed": 100 + cls, "road_length": length,
                                        "internal_step": COMFORT_SUBSTEP})
    return float(r["weighted_rms_heave_acceleration"][-1]), float(stop)


def comfort_csv_path():
    env = os.environ.get("HALFCAR_ROAD_COMFORT_CSV")
    return pathlib.Path(env) if env else WORKSPACE / "target" / "random_road_comfort.csv"


def test_weighted_rms_on_random_roads_matches_the_frequency_domain(unzipped):
    """Tolerance per run: the mean square over T of a Gaussian process with one-sided PSD S
    has relative std √(1/(B·T)) (B the equivalent bandwidth above), the RMS half of it; 3 of
    those std, plus 1 % for the start from rest and the line spectrum of the generated road
    against the integral. Over T = 1500 s with B of 2–6 Hz: 2.7–3.9 %."""
    rows = []
    for cls in CLASSES:
        for kmh in SPEEDS_KMH:
            v = kmh / 3.6
            predicted, bandwidth = predicted_weighted_rms(cls, v)
            measured, duration = measured_weighted_rms(unzipped, cls, v)
            tol = 3 * 0.5 / np.sqrt(bandwidth * duration) + 0.01
            rows.append(dict(road_class="ABCD"[cls - 1], speed_kmh=kmh, predicted=predicted,
                             measured=measured, deviation=measured / predicted - 1,
                             tolerance=tol, duration_s=duration, bandwidth_hz=bandwidth))
    path = comfort_csv_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    lines = ["class  km/h  predicted  measured  deviation  tolerance  (m/s2, passive)"]
    lines += [f"  {r['road_class']}    {r['speed_kmh']:3d}   {r['predicted']:.4f}    "
              f"{r['measured']:.4f}   {100 * r['deviation']:+6.2f} %   {100 * r['tolerance']:5.2f} %"
              for r in rows]
    FIGURES.append("Wk-weighted RMS on ISO 8608 roads, frequency vs time domain:\n" +
                   "\n".join(lines))
    print("\n".join(lines))
    bad = [r for r in rows if abs(r["deviation"]) > r["tolerance"]]
    assert not bad, "\n".join(lines)
