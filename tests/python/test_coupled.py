"""The car coupled with a driveline in real masters (issue 7): target/coupled/ of `cargo xtask
coupled`, loaded by libcosim (libcosimpy) and by the FMPy master of coupled/masters.py.

What is checked, each against a figure computed here and not by the code under test:
* libcosim loads OspSystemStructure.xml and the .ssp and runs them, logging nothing of ours (the
  one line it logs is the FMI Library's known complaint about `time` having no start value,
  which FMI 2.0 forbids it to have);
* FMPy reads the .ssp against the SSP 1.0 schema; connectors carry the FMUs' own units;
* damper_mode set through libcosim takes effect and is what the car reports;
* libcosim and the FMPy master agree to 1e-9 (relative, per signal) at the same step;
* first-order input derivatives lower the coupling error of the FMPy master;
* the braking run is timed as designed (0.6 g, 0.5 s before the bump, released at 20 km/h);
* the launch starts from standstill (vehicle_speed = 0).
(That a constant pitch moment M alone moves the static tire loads by ∓M/(L1+L2) is
test_pitch_moment.py's, for every damper mode.)
Missing files are a FAILURE: run `cargo xtask coupled`.
"""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

WORKSPACE = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(WORKSPACE / "coupled"))
import masters  # noqa: E402

G = 9.81
# The FMI Library's message for `time` (FMI 2.0 requires it to have no start; the Reference
# FMUs get the same line): the only thing libcosim may log at warning level or above.
FMIL_TIME_BUG = "Start attribute is required for this causality, variability and initial combination"
# Short windows keep the suite fast: the braking run brakes at 1 s and the front wheel meets
# the bump 0.5 s later; by 2.5 s both wheels have crossed it.
WINDOW = 2.5


def entries(archive: pathlib.Path) -> dict[str, int]:
    with zipfile.ZipFile(archive) as z:
        return {i.filename: i.CRC for i in z.infolist()}


@pytest.fixture(scope="module")
def coupled(fmu_path) -> pathlib.Path:
    d = fmu_path.parent.parent / "coupled"
    needed = ["OspSystemStructure.xml", "HalfCarWithDriveline.ssp", "HalfCarSuspension.fmu",
              "Driveline.fmu", "scenarios.json", "results_libcosim.csv", "results_fmpy.csv",
              "coupling_error.csv", "index.html"]
    missing = [n for n in needed if not (d / n).is_file()]
    if missing:
        pytest.fail(f"{d} lacks {missing}: run `cargo xtask coupled` first", pytrace=False)
    # The same contents, not a newer mtime: `cargo xtask demo` repackages the .fmu after this
    # (with new timestamps in the archive), so the entries' CRCs are compared.
    if entries(d / "HalfCarSuspension.fmu") != entries(fmu_path):
        pytest.fail(f"{d} was made from another {fmu_path.name}: run `cargo xtask coupled` "
                    "again", pytrace=False)
    return d


@pytest.fixture(scope="module")
def spec(coupled) -> dict:
    return json.loads((coupled / "scenarios.json").read_text())


def scenario(spec, name) -> dict:
    return next(s for s in spec["scenarios"] if s["name"] == name)


def setting(s, component, variable):
    return next(x["value"] for x in s["settings"]
                if x["component"] == component and x["variable"] == variable)


@pytest.fixture(scope="module")
def fmpy_master(coupled):
    with masters.FmpyMaster(coupled / "HalfCarWithDriveline.ssp") as m:
        yield m


def model_variables(fmu: pathlib.Path) -> dict:
    import fmpy
    return {v.name: v for v in fmpy.read_model_description(str(fmu)).modelVariables}


# ------------------------------------------------------------------------------ system files

def test_libcosim_loads_both_system_files_and_logs_nothing_of_ours(coupled):
    """Each file in a fresh process, so its log is its own; 0.1 s of simulation each."""
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); import masters, pathlib;"
        "r = masters.run_libcosim(pathlib.Path(sys.argv[2]), None, 0.1);"
        "print(len(r.time), r.time[-1])"
    )
    for name in ("OspSystemStructure.xml", "HalfCarWithDriveline.ssp"):
        p = subprocess.run([sys.executable, "-c", script, str(WORKSPACE / "coupled"),
                            str(coupled / name)], capture_output=True, text=True, timeout=120)
        # libcosim logs to stdout; the script's own line is the last one.
        log = (p.stdout + p.stderr).splitlines()
        assert p.returncode == 0, f"{name}: " + "\n".join(log[-20:])
        # 1 ms steps from 0 to 0.1 s: 101 samples, the last at 0.1 s.
        assert p.stdout.splitlines()[-1].split() == ["101", "0.1"], f"{name}: {log[-1]}"
        ours = [line for line in log
                if ("[warning]" in line or "[error]" in line) and FMIL_TIME_BUG not in line]
        assert not ours, f"{name}: libcosim logged\n" + "\n".join(ours)


def test_ssp_is_valid_ssp_1_0_with_the_fmus_units(coupled):
    from fmpy.ssp.ssd import read_ssd

    ssp = coupled / "HalfCarWithDriveline.ssp"
    ssd = read_ssd(str(ssp))  # raises unless SystemStructure.ssd validates against SSP 1.0
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    experiment = root.find("ssd:DefaultExperiment", ns)
    assert (float(experiment.get("startTime")), float(experiment.get("stopTime"))) == (0.0, 10.0)
    defined = {u.get("name") for u in root.findall("ssd:Units/ssc:Unit", ns)}
    for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", ns):
        assert comp.get("source") in names, f"{comp.get('source')} is not in the .ssp"
        variables = model_variables(coupled / pathlib.Path(comp.get("source")).name)
        for c in comp.findall("ssd:Connectors/ssd:Connector", ns):
            real = c.find("ssc:Real", ns)
            v = variables[c.get("name")]
            assert c.get("kind") == v.causality
            assert real.get("unit") == v.unit and real.get("unit") in defined, c.get("name")
    wires = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections}
    assert wires == {("driveline", "vehicle_speed", "car", "vehicle_speed"),
                     ("driveline", "pitch_moment", "car", "pitch_moment"),
                     ("car", "tire_load_front", "driveline", "tire_load_front"),
                     ("car", "tire_load_rear", "driveline", "tire_load_rear")}


def test_fmpys_own_ssp_simulation_runs_the_ssp(coupled):
    """FMPy's simulate_ssp runs the file as it is (it ignores the parameter bindings, so the
    driveline keeps its defaults: standstill, no throttle, which is why the masters do not use
    it; see coupled/masters.py)."""
    from fmpy.ssp.simulation import simulate_ssp

    r = simulate_ssp(str(coupled / "HalfCarWithDriveline.ssp"), stop_time=0.05, step_size=1e-3)
    assert len(r) == 50 and np.all(np.isfinite(r["car.tire_load_front"]))


def test_osp_initial_values_are_typed_as_the_fmus_declare_them(coupled):
    root = ET.parse(coupled / "OspSystemStructure.xml").getroot()
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    for sim in root.findall("o:Simulators/o:Simulator", ns):
        variables = model_variables(coupled / sim.get("source"))
        for iv in sim.findall("o:InitialValues/o:InitialValue", ns):
            (typed,) = list(iv)
            kind = typed.tag.split("}")[1]
            assert kind == variables[iv.get("variable")].type, iv.get("variable")
    assert float(root.find("o:BaseStepSize", ns).text) == 1e-3


# ------------------------------------------------------------------------------ the runs

def test_damper_mode_set_through_libcosim_takes_effect(coupled, spec):
    """The file says self_tuning (3); passive (1) is set through libcosim's initial-value API.

    The two must differ in body acceleration over the bump, and the car must report the mode
    that was set. The self-tuning actuator cuts the peak heave acceleration by tens of percent in
    the demo; a 5 % difference is far outside the agreement of two runs of the same mode (0)."""
    osp = coupled / "OspSystemStructure.xml"
    default = scenario(spec, spec["default"])
    assert setting(default, "car", "damper_mode") == 3
    passive = [dict(s, value=1) if s["variable"] == "damper_mode" else s
               for s in default["settings"]]
    runs = {3: masters.run_libcosim(osp, None, WINDOW),
            1: masters.run_libcosim(osp, passive, WINDOW)}
    for mode, run in runs.items():
        assert set(run["car.damper_mode"]) == {mode}
    peak = {m: np.max(np.abs(r["car.body_heave_acceleration"])) for m, r in runs.items()}
    assert abs(peak[3] - peak[1]) > 0.05 * peak[1], peak


@pytest.mark.parametrize("name", ["braking_passive", "launch_self_tuning"])
def test_libcosim_and_fmpy_agree_to_1e_9(coupled, spec, fmpy_master, name):
    s = scenario(spec, name)
    osp = masters.run_libcosim(coupled / "OspSystemStructure.xml", s["settings"], WINDOW)
    ssp = masters.run_libcosim(coupled / "HalfCarWithDriveline.ssp", s["settings"], WINDOW)
    fm = fmpy_master.run(s["settings"], WINDOW, spec["step"])
    assert np.array_equal(osp.time, fm.time)
    for col in osp.columns:
        scale = max(np.max(np.abs(osp[col])), 1e-300)
        assert np.max(np.abs(fm[col] - osp[col])) <= 1e-9 * scale, col
        assert np.max(np.abs(ssp[col] - osp[col])) <= 1e-9 * scale, col


def test_input_derivatives_lower_the_coupling_error(spec, fmpy_master):
    """FMPy at 5, 10 and 20 ms against 0.5 ms with derivatives: the passive launch over the bump.

    Body pitch, heave acceleration and speed: the error must grow with the step when the
    inputs are held (ZOH, a first-order method) and be lower with first-order input
    derivatives at every step. The reference's own error is far below that of a 5 ms run (ten
    times finer, with derivatives). The launch is the manoeuvre whose inputs are continuous
    after t = 0; the braking run's pitch moment jumps when the brakes go on, and extrapolating
    a jump from the last two outputs makes that one step worse: README and report say so, with
    the figures. (Passive: the self-tuning car costs far more per step on a speed ramp, and the
    coupling error is the coupling's, not the damper's.)"""
    s = scenario(spec, "launch_passive")
    ref_step, steps = 5e-4, (5e-3, 1e-2, 2e-2)
    signals = ("car.body_pitch", "car.body_heave_acceleration", "driveline.vehicle_speed")
    ref = fmpy_master.run(s["settings"], WINDOW, ref_step, derivatives=True)
    errors = {}
    for h in steps:
        at = slice(None, None, round(h / ref_step))
        for derivatives in (False, True):
            r = fmpy_master.run(s["settings"], WINDOW, h, derivatives=derivatives)
            errors[h, derivatives] = [np.max(np.abs(r[c] - ref[c][at])) for c in signals]
    for i, signal in enumerate(signals):
        zoh = [errors[h, False][i] for h in steps]
        foh = [errors[h, True][i] for h in steps]
        assert zoh == sorted(zoh), f"{signal}: ZOH error does not grow with the step: {zoh}"
        for h, a, b in zip(steps, zoh, foh):
            assert b < a, f"{signal} at {h * 1e3:.0f} ms: derivatives {b:.3e} >= ZOH {a:.3e}"


@pytest.fixture(scope="module")
def libcosim_results(coupled) -> dict[str, dict[str, np.ndarray]]:
    """results_libcosim.csv of `cargo xtask coupled`: run name -> column -> values."""
    with open(coupled / "results_libcosim.csv", newline="") as f:
        rows = list(csv.reader(f))
    out: dict[str, list] = {}
    for r in rows[1:]:
        out.setdefault(r[0], []).append([float(x) for x in r[1:]])
    return {k: dict(zip(rows[0][1:], np.array(v).T)) for k, v in out.items()}


def test_braking_run_is_timed_and_scaled_as_designed(libcosim_results, spec):
    """From the libcosim results: 0.6 g at brake onset, the front wheel on the bump 0.5 s
    after it, release at 20 km/h. Tolerances: onset and bump are sampled at 1 ms (two samples
    of slack), and the deceleration at onset is that of 60 km/h exactly (0.2 % for the drag
    change within the first step)."""
    runs = libcosim_results
    step = spec["step"]
    for mode in ("passive", "self_tuning"):
        r = runs[f"braking_{mode}"]
        t = r["time"]
        braking = r["driveline.brake_torque"] > 0
        onset = np.argmax(braking)
        on_bump = np.argmax(r["car.road_height_front"] != 0)
        assert abs((t[on_bump] - t[onset]) - 0.5) <= 2 * step + 1e-12, (t[onset], t[on_bump])
        a0 = r["driveline.longitudinal_acceleration"][onset]
        assert abs(a0 + 0.6 * G) <= 2e-3 * 0.6 * G, a0
        release = onset + np.argmax(~braking[onset:])
        v = r["driveline.vehicle_speed"]
        # Released inside the step in which the speed fell through 20 km/h: braking at its
        # start, the lowest speed of the run within one step of 0.6 g (or of the throttle's
        # lesser acceleration) of 20 km/h.
        assert v[release - 1] > 20 / 3.6
        assert abs(v.min() - 20 / 3.6) <= 0.6 * G * step, v.min() * 3.6
        assert r["driveline.drive_torque"][release] > 0  # full throttle after the release


def test_launch_starts_from_standstill(libcosim_results):
    """The car runs at vehicle_speed = 0: the launch run starts there and gets moving."""
    for mode in ("passive", "self_tuning"):
        r = libcosim_results[f"launch_{mode}"]
        assert r["car.vehicle_speed"][0] == 0.0 and r["car.vehicle_speed"][1] == 0.0
        assert r["driveline.vehicle_speed"][-1] > 20.0  # m/s after 10 s of full throttle
        assert np.all(np.isfinite(r["car.body_heave_acceleration"]))


def test_report_links_only_files_beside_it_and_shows_every_coupling_row(coupled):
    import html.parser
    import urllib.parse

    class Page(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.links, self.rows, self._table = [], [], None

        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            self.links += [a[k] for k in ("src", "href") if k in a]
            if tag == "table":
                self._table = a.get("id")
            if tag == "tr" and self._table == "coupling-error":
                self.rows.append(1)

    page = Page()
    page.feed((coupled / "index.html").read_text())
    for link in page.links:
        u = urllib.parse.urlparse(link)
        assert not u.scheme and not u.netloc and "/" not in link, f"not a file beside it: {link}"
        assert (coupled / link).is_file(), f"index.html links {link}, which does not exist"
    with open(coupled / "coupling_error.csv") as f:
        expected = sum(1 for _ in f) - 1  # rows without the header
    assert len(page.rows) - 1 == expected == 2 * 4 * 2  # 2 manoeuvres × 4 steps × 2 methods
