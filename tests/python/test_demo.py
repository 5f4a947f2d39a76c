"""The report of `cargo xtask demo` (target/report/): reproducible, complete, consistent.

The demo drives the .fmu through the Rust `fmi` importer; here FMPy runs the same cases and
must find the same numbers, the sweep must cover every speed, the tables every row, and the
page must link only files that exist. A missing report is a FAILURE: run `cargo xtask demo`.
"""

from __future__ import annotations

import csv
import html.parser
import math
import pathlib
import re
import urllib.parse

import numpy as np
import pytest

MODES = {"passive": 1, "semi_active": 2, "self_tuning": 3}
SPEEDS = list(range(10, 101))  # the sweep: 10-100 km/h in 1 km/h steps
DEMO_KMH = 40
STOP_TIME = 5.0
STEP = 1e-3
G = 9.81


@pytest.fixture(scope="module")
def report(fmu_path) -> pathlib.Path:
    """The report directory, beside the .fmu's target directory, checked to be current."""
    d = fmu_path.parent.parent / "report"
    index = d / "index.html"
    if not index.is_file():
        pytest.fail(f"no demo report at {index}: run `cargo xtask demo` first", pytrace=False)
    if fmu_path.stat().st_mtime > index.stat().st_mtime + 1.0:
        pytest.fail(f"{index} is older than {fmu_path}: run `cargo xtask demo` again",
                    pytrace=False)
    return d


@pytest.fixture(scope="module")
def metrics(report):
    with open(report / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


class _Page(html.parser.HTMLParser):
    """Collects links, table rows (with their cells) and the claims table of index.html."""

    def __init__(self):
        super().__init__()
        self.links, self.rows, self.tables = [], [], []
        self._row = None
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])
        if tag == "table":
            self.tables.append(a.get("id") or a.get("class") or "")
        elif tag == "tr":
            self._row = {"attrs": a, "cells": [], "table": self.tables[-1]}
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row["cells"].append(" ".join(" ".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def page(report) -> _Page:
    p = _Page()
    p.feed((report / "index.html").read_text(encoding="utf-8"))
    return p


def _series(report, mode):
    path = report / "series" / f"{mode}_{DEMO_KMH}kmh.csv"
    assert path.is_file(), f"the demo did not write {path}"
    return np.genfromtxt(path, delimiter=",", names=True)


@pytest.mark.parametrize("mode", list(MODES))
def test_fmpy_reproduces_the_demo_run(report, unzipped, mode):
    """The demo's 40 km/h run, repeated by FMPy in CS with the same steps and start values."""
    import fmpy
    demo = _series(report, mode)
    names = [n for n in demo.dtype.names if n != "time"]
    res = fmpy.simulate_fmu(str(unzipped), fmi_type="CoSimulation", start_time=0.0,
                            stop_time=STOP_TIME, output_interval=STEP,
                            start_values={"damper_mode": MODES[mode],
                                          "vehicle_speed": DEMO_KMH / 3.6},
                            output=names)
    assert len(res) == len(demo) == round(STOP_TIME / STEP) + 1
    np.testing.assert_allclose(res["time"], demo["time"], rtol=0, atol=1e-12)
    for n in names:
        # Relative 1e-9, with a floor for the zero crossings: FMPy and the demo's runner compute
        # the communication points differently, so their steps differ in the last bits, and the
        # exact stepper's choices follow those bits (the step length a cached discretisation is
        # built for; exact step or RK4 fallback where a step end meets a road breakpoint). Both
        # choices are correct and agree to RK4's error, 1.1e-9 of a peak at most
        # (test_step_accuracy's step independence): 1e-8 of the peak (measured 1e-11).
        scale = max(np.max(np.abs(demo[n])), 1e-300)
        np.testing.assert_allclose(res[n], demo[n], rtol=1e-9, atol=1e-8 * scale,
                                   err_msg=f"{mode}: {n} differs between FMPy and the demo")


def test_sweep_covers_every_speed_and_mode(metrics):
    by_mode = {m: sorted(float(r["speed_kmh"]) for r in metrics if r["damper_mode"] == m)
               for m in MODES}
    for m, speeds in by_mode.items():
        assert speeds == [float(v) for v in SPEEDS], f"{m}: speeds {speeds}"
    assert len(metrics) == len(MODES) * len(SPEEDS)


def test_ratios_are_to_the_passive_run_at_the_same_speed(metrics):
    passive = {r["speed_kmh"]: r for r in metrics if r["damper_mode"] == "passive"}
    keys = [k for k in metrics[0] if k.endswith("_ratio_to_passive")]
    assert len(keys) >= 10
    for r in metrics:
        p = passive[r["speed_kmh"]]
        for k in keys:
            base = k[: -len("_ratio_to_passive")]
            num, den = float(r[base]), float(p[base])
            got = float(r[k])
            if den == 0.0:
                assert math.isnan(got), (r["speed_kmh"], r["damper_mode"], k)
            else:
                assert got == pytest.approx(num / den, rel=1e-12), (r["speed_kmh"], k)


def test_metrics_agree_with_the_recorded_series(report, metrics):
    """Recompute the 40 km/h figures from the series files, independently of the Rust code."""
    ms, mu1, mu2, l1, l2 = 1700.0, 100.0, 80.0, 1.6, 1.1
    static = {"front": ms * G * l2 / (l1 + l2) + mu1 * G,
              "rear": ms * G * l1 / (l1 + l2) + mu2 * G}
    for mode in MODES:
        s = _series(report, mode)
        row = next(r for r in metrics
                   if float(r["speed_kmh"]) == DEMO_KMH and r["damper_mode"] == mode)
        acc = s["body_heave_acceleration"]
        z = s["body_heave"]
        outside = np.nonzero(np.abs(z) > 0.02 * np.max(np.abs(z)))[0]
        expect = {
            "peak_heave_acceleration": np.max(np.abs(acc)),
            "rms_heave_acceleration": np.sqrt(np.mean(acc ** 2)),
            "peak_pitch_acceleration": np.max(np.abs(s["body_pitch_acceleration"])),
            "weighted_rms_heave_acceleration": s["weighted_rms_heave_acceleration"][-1],
            "vibration_dose_value": s["vibration_dose_value"][-1],
            "peak_suspension_travel": max(np.max(np.abs(s["suspension_deflection_front"])),
                                          np.max(np.abs(s["suspension_deflection_rear"]))),
            "peak_tire_force_ratio": max(np.max(np.abs(s[f"tire_force_{c}"])) / static[c]
                                         for c in static),
            "settling_time_heave": s["time"][outside[-1]],
            "peak_actuator_force": max(np.max(np.abs(s["actuator_force_front"])),
                                       np.max(np.abs(s["actuator_force_rear"]))),
            "peak_wheel_displacement_front": np.max(np.abs(s["wheel_displacement_front"])),
        }
        for k, v in expect.items():
            # 1e-9: the static load here is from DESIGN's formula, the demo reads it off the FMU.
            assert float(row[k]) == pytest.approx(v, rel=1e-9, abs=1e-12), (mode, k)


def test_report_tables_hold_every_row(page, metrics):
    full = [r for r in page.rows if r["table"] == "metrics-all" and "data-speed" in r["attrs"]]
    decades = [r for r in page.rows
               if r["table"] == "metrics-decades" and "data-speed" in r["attrs"]]
    key = lambda r: (float(r["attrs"]["data-speed"]), r["attrs"]["data-mode"])  # noqa: E731
    assert sorted(map(key, full)) == sorted((float(r["speed_kmh"]), r["damper_mode"])
                                            for r in metrics)
    assert sorted(map(key, decades)) == sorted((float(v), m) for v in range(10, 101, 10)
                                               for m in MODES)
    csv_rows = {(float(r["speed_kmh"]), r["damper_mode"]): r for r in metrics}
    for r in full:
        # Cells: km/h, mode, then the metrics in CSV order; the first metric is the peak
        # heave acceleration, shown to 4 significant digits.
        shown = float(r["cells"][2].split()[0])
        want = float(csv_rows[key(r)]["peak_heave_acceleration"])
        assert shown == pytest.approx(want, rel=6e-4), key(r)


def test_report_links_only_files_that_exist(report, page):
    assert page.links, "index.html links nothing"
    for link in page.links:
        u = urllib.parse.urlparse(link)
        if link.startswith("#"):
            continue
        assert not u.scheme and not u.netloc and not link.startswith("/"), \
            f"not a relative link: {link}"
        target = report / urllib.parse.unquote(u.path)
        assert target.is_file(), f"index.html links {link}, which does not exist"
    figures = {pathlib.Path(x).stem for x in page.links if x.endswith(".png")}
    assert {"fig2_wheel_displacement", "fig3_body_acceleration", "fig4_body_displacement",
            "fig5_rms_vs_speed", "pitch", "actuator_force", "equivalent_damping",
            "tire_load"} <= figures
    for f in figures:
        assert (report / f"{f}.svg").is_file(), f"{f}: PNG without SVG"
        assert (report / f"{f}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_claims_are_stated_with_the_critical_speed_of_the_sweep(page, metrics):
    claims = [r for r in page.rows if r["table"] == "claims" and r["cells"][0] != "the paper says"]
    assert len(claims) == 4
    for c in claims:
        assert c["cells"][3] in ("holds", "does not hold"), c["cells"]
    passive = [r for r in metrics if r["damper_mode"] == "passive"]
    top = max(passive, key=lambda r: float(r["rms_heave_acceleration"]))
    critical = next(c for c in claims if "critical speed" in c["cells"][0])
    assert re.search(rf"RMS largest at {float(top['speed_kmh']):.0f} km/h", critical["cells"][2])
    verdict = 30 <= float(top["speed_kmh"]) <= 50
    assert critical["cells"][3] == ("holds" if verdict else "does not hold")
