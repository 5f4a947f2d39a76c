"""The sweep on a real Dask cluster (sweep/dask_sweep.py) against `cargo xtask sweep`.

A scheduler and two worker processes talk TCP on 127.0.0.1; the client uploads the sweep's
code to them as it would to a remote cluster, sends the .fmu as bytes, and the workers run
it with FMPy. Both sweeps call the same binary with the same FMI calls in the same order and
compute the metrics with the same arithmetic in the same order, so the CSVs must be equal
character for character (and so value for value): there is no tolerance to state.
`cargo xtask sweep` is run here (`--fmu` the .fmu under test), so both sweeps see one binary.
"""

from __future__ import annotations

import csv
import io
import os
import pathlib
import subprocess
import sys

import pytest

WORKSPACE = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(WORKSPACE))
from sweep import dask_sweep, grid  # noqa: E402

STOP_TIME = "2"
# damper_mode x vehicle_speed: 2 x 3 runs of 2 s; and a grid whose first run the FMU refuses
# (a wheel without mass lies inside the declared bounds but is no car).
GRIDS = {
    "modes_speeds": ["--set", "damper_mode=1,3", "--set", "vehicle_speed=5:15:5",
                     "--stop-time", STOP_TIME],
    "refused_run": ["--set", "unsprung_mass_front=0,100", "--stop-time", "0.2"],
}


def cargo_xtask_sweep(args, fmu, out=None, check=True):
    cmd = [os.environ.get("CARGO", "cargo"), "xtask", "sweep", "--fmu", str(fmu)] + args
    if out is not None:
        cmd += ["--out", str(out)]
    r = subprocess.run(cmd, cwd=WORKSPACE, capture_output=True, text=True, timeout=900)
    if check and r.returncode != 0:
        pytest.fail(f"`{' '.join(cmd)}` failed:\n{r.stdout}\n{r.stderr}", pytrace=False)
    return r


@pytest.fixture(scope="module")
def xtask_csv(fmu_path, tmp_path_factory):
    """grid name -> metrics.csv text of `cargo xtask sweep`."""
    out = {}
    for name, args in GRIDS.items():
        d = tmp_path_factory.mktemp(f"xtask_{name}")
        cargo_xtask_sweep(args, fmu_path, d)
        out[name] = (d / "metrics.csv").read_text()
    return out


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of two worker processes on TCP localhost, and its client."""
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                      host="127.0.0.1", dashboard_address=None) as c, Client(c) as client:
        client.wait_for_workers(2, timeout=60)
        yield c, client


@pytest.fixture(scope="module")
def dask_csv(cluster, fmu_path, tmp_path_factory):
    """grid name -> metrics.csv text of dask_sweep.py on the cluster (its command line)."""
    c, _ = cluster
    out = {}
    for name, args in GRIDS.items():
        d = tmp_path_factory.mktemp(f"dask_{name}")
        rc = dask_sweep.main(args + ["--fmu", str(fmu_path), "--scheduler", c.scheduler_address,
                                     "--out", str(d), "--chunk", "1"])
        assert rc == 0
        out[name] = (d / "metrics.csv").read_text()
    return out


def test_the_cluster_is_two_processes_over_tcp(cluster):
    c, client = cluster
    assert c.scheduler_address.startswith("tcp://127.0.0.1:")
    workers = client.scheduler_info()["workers"]
    assert len(workers) == 2 and all(a.startswith("tcp://127.0.0.1:") for a in workers)
    pids = client.run(os.getpid)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()


def rows(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_dask_sweep_equals_xtask_sweep_value_for_value(xtask_csv, dask_csv):
    text_x, text_d = xtask_csv["modes_speeds"], dask_csv["modes_speeds"]
    rx, rd = rows(text_x), rows(text_d)
    # The grid, in grid order (first --set slowest), written out here.
    assert [(r["damper_mode"], r["vehicle_speed"]) for r in rx] == [
        (m, v) for m in ("1", "3") for v in ("5", "10", "15")]
    assert list(rx[0]) == ["damper_mode", "vehicle_speed", "peak_heave_acceleration",
                           "rms_heave_acceleration", "peak_pitch_acceleration",
                           "rms_pitch_acceleration", "weighted_rms_heave_acceleration",
                           "vibration_dose_value", "peak_suspension_travel",
                           "settling_time_heave", "error"]
    assert all(r["error"] == "" for r in rx + rd)
    for a, b in zip(rx, rd, strict=True):
        for k in a:
            if k != "error":
                assert float(a[k]) == float(b[k]), (k, a, b)
                assert float(a[k]) > 0.0 or k == "settling_time_heave", (k, a)
    # and the same text: the same shortest round-trip form of every float
    assert text_d == text_x


def test_a_refused_run_is_a_row_with_the_fmus_reason_in_both(xtask_csv, dask_csv):
    rx, rd = rows(xtask_csv["refused_run"]), rows(dask_csv["refused_run"])
    assert len(rx) == len(rd) == 2
    for r in (rx[0], rd[0]):
        assert r["unsprung_mass_front"] == "0"
        assert r["peak_heave_acceleration"] == "" and "run 0" in r["error"]
        assert "unsprung_mass_front = 0 is invalid" in r["error"], r["error"]
    # the run after it (a new instance) is unaffected, and the same in both
    assert rx[1] == rd[1] and rx[1]["error"] == ""


@pytest.mark.parametrize("setting, message", [
    ("sprung_mas=1700", "sprung_mas: no such variable in modelDescription.xml"),
    ("body_heave=0", "a sweep sets parameters and inputs only"),
    ("sprung_mass=1500,2e5", "200000 kg is above its declared max 100000 kg"),
    ("damper_mode=1.5", "not an integer"),
    ("vehicle_speed=10:5:1", "a range runs from low to high"),
    ("vehicle_speed=5:10", "must be start:stop:step"),
])
def test_a_bad_grid_is_refused_before_any_run(setting, message, fmu_path, capsys):
    # dask_sweep.py: exit code 2 and the reason, without starting a cluster
    assert dask_sweep.main(["--set", setting, "--fmu", str(fmu_path)]) == 2
    assert message in capsys.readouterr().err
    # cargo xtask sweep: a failure with the same reason, and no run started
    r = cargo_xtask_sweep(["--set", setting], fmu_path, check=False)
    assert r.returncode != 0 and message in r.stderr, r.stderr
    assert "runs of" not in r.stdout


def test_stop_time_must_be_whole_steps():
    with pytest.raises(grid.GridError, match="not a whole number of --step"):
        grid.check_timing(1.0005, 1e-3)
    grid.check_timing(5.0, 1e-3)


@pytest.mark.parametrize("x, rust", [
    # What Rust's `{}` prints for these f64 (shortest round-trip digits, never an exponent).
    (1500.0, "1500"), (0.25, "0.25"), (0.1 + 0.2, "0.30000000000000004"), (1e-7, "0.0000001"),
    (1e21, "1000000000000000000000"), (-0.0, "-0"), (-2.5e-3, "-0.0025"),
    (float("nan"), "NaN"), (float("inf"), "inf"), (3, "3"),
])
def test_numbers_are_written_as_xtask_writes_them(x, rust):
    assert grid.text(x) == rust
    if isinstance(x, float) and x == x:
        assert float(grid.text(x)) == x
