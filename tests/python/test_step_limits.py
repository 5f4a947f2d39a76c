"""The explicit-solver step limits in documentation/index.html, recomputed here.

The eigenvalues come from the independent reference (reference.py: the plant and the LQR
closed loop; test_comfort.wk_lti: ISO 2631-1 Wk), not from the FMU. Explicit Euler is stable
for h*lam in |1 + z| <= 1, i.e. h <= 2 zeta / omega; RK4 for |1 + z + z^2/2 + z^3/6 + z^4/24|
<= 1, found here by bisection along the ray of each eigenvalue. The documentation rounds to
three digits, hence the 0.5 % tolerance.
"""

import re
import zipfile

import fmpy
import numpy as np
import pytest

import reference
from test_comfort import wk_lti

DOC_TOL = 0.005  # the documented figures have three significant digits


def _euler_limit(lam):
    return -2 * lam.real / abs(lam) ** 2


def _rk4_limit(lam):
    direction = lam / abs(lam)
    growth = lambda r: abs(np.polyval([1 / 24, 1 / 6, 1 / 2, 1, 1], r * direction))  # noqa: E731
    lo, hi = 0.0, 0.01
    while growth(hi) <= 1.0:  # the region is star-shaped along these rays: first exit is the limit
        lo, hi = hi, hi + 0.01
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if growth(mid) <= 1.0 else (lo, mid)
    return lo / abs(lam)


def _upper(lams):
    """One of each conjugate pair, largest |lam| first."""
    return sorted((l for l in lams if l.imag > 0), key=abs, reverse=True)


def _modes():
    """(id, eigenvalue) for every documented row."""
    p = reference.Params()
    passive, _, _ = reference.Plant(p).relative_model()
    closed = reference.Lqr(p).Acl
    wk = wk_lti().to_ss().A
    rows = [("wk", _upper(np.linalg.eigvals(wk))[0])]
    for mode, a in (("passive", passive), ("self_tuning", closed)):
        # the two fastest pairs are the wheels; the lighter (80 kg) rear wheel hops faster
        # in the passive car: tell them apart by the eigenvector's weight on the wheels
        lams, vecs = np.linalg.eig(a)
        hop = [(l, v) for l, v in zip(lams, vecs.T) if l.imag > 0]
        hop = sorted(hop, key=lambda lv: abs(lv[0]), reverse=True)[:2]
        for l, v in hop:
            # relative state [d1, d2, e1, e2, ...]: e_i is wheel i's tire deflection
            front = abs(v[2]) > abs(v[3])
            rows.append((f"hop-{'front' if front else 'rear'}-{mode}", l))
    return rows


@pytest.fixture(scope="module")
def documentation(fmu_path):
    with zipfile.ZipFile(fmu_path) as z:
        return z.read("documentation/index.html").decode()


def _cell(html, cell_id):
    m = re.search(rf'id="{re.escape(cell_id)}">([0-9.]+)', html)
    assert m, f"no cell {cell_id} in documentation/index.html"
    return float(m.group(1))


@pytest.mark.parametrize("row,lam", _modes(), ids=[r for r, _ in _modes()])
def test_documented_eigenvalues_and_step_limits(documentation, row, lam):
    omega = abs(lam)
    expected = {
        "f": omega / (2 * np.pi),
        "zeta": -lam.real / omega,
        "euler": _euler_limit(lam) * 1e3,
        "rk4": _rk4_limit(lam) * 1e3,
    }
    for key, value in expected.items():
        shown = _cell(documentation, f"{row}-{key}")
        assert shown == pytest.approx(value, rel=DOC_TOL), (row, key, shown, value)


def test_the_binding_limits_are_the_smallest(documentation):
    modes = _modes()
    euler = min(_euler_limit(l) for _, l in modes)
    rk4 = min(_rk4_limit(l) for _, l in modes)
    assert euler * 1e3 == pytest.approx(2.25, rel=DOC_TOL)
    assert rk4 * 1e3 == pytest.approx(4.30, rel=DOC_TOL)
    assert "h &lt; 2.25 ms" in documentation and "h &lt; 4.3 ms" in documentation


def _euler_peak(unzipped, mode, h):
    """Peak |weighted_heave_acceleration| of a 3 s FMPy Euler run (one step per output
    interval); inf if the FMU refused a non-finite state (FMPy raises)."""
    try:
        res = fmpy.simulate_fmu(str(unzipped), fmi_type="ModelExchange", solver="Euler",
                                step_size=h, output_interval=h, stop_time=3.0,
                                record_events=False,
                                start_values={"damper_mode": mode, "vehicle_speed": 40 / 3.6},
                                output=["weighted_heave_acceleration"])
    except Exception:  # noqa: BLE001 - the FMU's fmi2Error on a non-finite state
        return np.inf
    return float(np.nanmax(np.abs(res["weighted_heave_acceleration"])))


@pytest.mark.parametrize("mode", [reference.PASSIVE, reference.SELF_TUNING])
def test_fmpy_euler_is_stable_below_the_limit_and_diverges_above(unzipped, mode):
    # Below: |1 + h lam| = 0.95 for the Wk pair at 0.95 x 2.25 ms, so the run stays at the
    # physical size (a few m/s^2). Above: 1.1 x the limit grows the Wk pair by 1.105 per step,
    # e^(1212 * 0.0994) = 1e52 over 3 s: far beyond 1e6 m/s^2 whatever it starts from (>= 1e-30).
    stable = _euler_peak(unzipped, mode, 0.95 * 2.251e-3)
    unstable = _euler_peak(unzipped, mode, 1.1 * 2.251e-3)
    assert stable < 20.0, stable
    assert unstable > 1e6, unstable
