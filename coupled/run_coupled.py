"""Runs the coupled manoeuvres through libcosim and FMPy and measures the coupling error.

    python coupled/run_coupled.py target/coupled

reads target/coupled/scenarios.json (written by `cargo xtask coupled` with the system files) and
writes, beside it:

  results_libcosim.csv   every run through libcosim, loading OspSystemStructure.xml
  results_fmpy.csv       every run through the FMPy master, loading HalfCarWithDriveline.ssp
  metrics.csv            per run: pitch dive/squat, peak body acceleration, minimum tire loads,
                         time with a tire lifted off, wall time per master
  agreement.csv          per run and signal: FMPy against libcosim (OSP), and libcosim loading
                         the .ssp against libcosim loading the OSP file
  coupling_error.csv     FMPy at 1, 5, 10, 20 ms, held inputs (ZOH) and first-order input
                         derivatives, against the same system at 0.1 ms
"""

from __future__ import annotations

import csv
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import masters  # noqa: E402

COUPLING_STEPS_MS = [1, 5, 10, 20]
REFERENCE_STEP = 1e-4
# The coupling error is measured on the passive car, both manoeuvres: it is the coupling's
# error, not the damper's, and the self-tuning car costs several times more per step when its
# speed input ramps (it re-prepares its road preview every internal step), which at 0.1 ms
# would make the reference runs minutes long.
COUPLING_MODE = "passive"


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max|a − b| over max|b|: one relative figure per signal (absolute when b is all zero)."""
    scale = float(np.max(np.abs(b)))
    diff = float(np.max(np.abs(a - b)))
    return diff / scale if scale > 0 else diff


def lift_off_time(run: masters.Run, name: str) -> float:
    """Time a tire load spends below zero, s (a real tire would have left the road)."""
    dt = np.diff(run.time)
    return float(np.sum(dt[run[name][1:] < 0.0]))


def metrics_row(scenario: dict, runs: dict[str, masters.Run]) -> dict:
    r = runs["libcosim"]
    pitch = r["car.body_pitch"]
    return {
        "scenario": scenario["name"],
        "manoeuvre": scenario["manoeuvre"],
        "mode": scenario["mode"],
        "pitch_dive_deg": float(np.degrees(pitch.min())),
        "pitch_squat_deg": float(np.degrees(pitch.max())),
        "peak_heave_acceleration_m_s2": float(np.max(np.abs(r["car.body_heave_acceleration"]))),
        "peak_pitch_acceleration_rad_s2": float(np.max(np.abs(r["car.body_pitch_acceleration"]))),
        "min_tire_load_front_N": float(r["car.tire_load_front"].min()),
        "min_tire_load_rear_N": float(r["car.tire_load_rear"].min()),
        "lift_off_front_s": lift_off_time(r, "car.tire_load_front"),
        "lift_off_rear_s": lift_off_time(r, "car.tire_load_rear"),
        "end_speed_m_s": float(r["driveline.vehicle_speed"][-1]),
        "wall_libcosim_osp_s": runs["libcosim"].wall_s,
        "wall_libcosim_ssp_s": runs["libcosim_ssp"].wall_s,
        "wall_fmpy_s": runs["fmpy"].wall_s,
    }


def write_runs(path: pathlib.Path, runs: dict[str, masters.Run]):
    names = [masters.column(c, v) for c, v in masters.SIGNALS + masters.INTEGER_SIGNALS]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scenario", "time"] + names)
        for scenario, run in runs.items():
            for k, t in enumerate(run.time):
                w.writerow([scenario, repr(float(t))] + [repr(float(run[n][k])) for n in names])


def write_rows(path: pathlib.Path, rows: list[dict]):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


def coupling_error(fmpy: masters.FmpyMaster, scenario: dict, stop: float) -> list[dict]:
    """FMPy at each step, ZOH and derivatives, against the 0.1 ms run with derivatives.

    The reference uses derivatives too: its own coupling error is then far below that of every
    coarse run, so the differences are the coarse runs' errors. Signals are compared at the
    coarse run's communication points, which all lie on the reference's grid; the peak body
    acceleration of each run is compared with the reference's peak over those same points, so
    a coarse grid's missing the true peak between samples does not count as coupling error.
    """
    ref = fmpy.run(scenario["settings"], stop, REFERENCE_STEP, derivatives=True)
    rows = []
    for ms in COUPLING_STEPS_MS:
        ratio = round(ms * 1e-3 / REFERENCE_STEP)
        at = slice(None, None, ratio)
        for method in ("zoh", "derivatives"):
            run = fmpy.run(scenario["settings"], stop, ms * 1e-3,
                           derivatives=method == "derivatives")
            if len(run.time) != len(ref.time[at]) or not np.allclose(run.time, ref.time[at]):
                raise RuntimeError(f"{ms} ms run is not on the reference grid")

            def err(name):
                return float(np.max(np.abs(run[name] - ref[name][at])))

            acc, acc_ref = (np.max(np.abs(x["car.body_heave_acceleration"][s]))
                            for x, s in ((run, slice(None)), (ref, at)))
            rows.append({
                "manoeuvre": scenario["manoeuvre"],
                "mode": scenario["mode"],
                "step_ms": ms,
                "method": method,
                "speed_error_m_s": err("driveline.vehicle_speed"),
                "distance_error_m": err("car.distance_travelled"),
                "pitch_error_rad": err("car.body_pitch"),
                "pitch_error_rel": err("car.body_pitch") / float(np.max(np.abs(ref["car.body_pitch"]))),
                "heave_acceleration_error_m_s2": err("car.body_heave_acceleration"),
                "peak_acceleration_error_rel": float(abs(acc - acc_ref) / acc_ref),
                "wall_s": run.wall_s,
            })
            print(f"  coupling error {scenario['manoeuvre']} {ms:>2} ms {method:<11} "
                  f"pitch {rows[-1]['pitch_error_rad']:.3e} rad, speed "
                  f"{rows[-1]['speed_error_m_s']:.3e} m/s, peak acc "
                  f"{rows[-1]['peak_acceleration_error_rel']:.3e}", flush=True)
    return rows


def main(directory: pathlib.Path) -> int:
    started = time.perf_counter()
    spec = json.loads((directory / "scenarios.json").read_text())
    step, stop = spec["step"], spec["stop_time"]
    osp = directory / "OspSystemStructure.xml"
    ssp = directory / "HalfCarWithDriveline.ssp"
    results: dict[str, dict[str, masters.Run]] = {"libcosim": {}, "libcosim_ssp": {}, "fmpy": {}}
    metrics, agreement, coupling = [], [], []
    with masters.FmpyMaster(ssp) as fmpy:
        for scenario in spec["scenarios"]:
            name = scenario["name"]
            # The run the system files carry is run from the files' own values alone.
            overrides = None if name == spec["default"] else scenario["settings"]
            runs = {
                "libcosim": masters.run_libcosim(osp, overrides, stop),
                "libcosim_ssp": masters.run_libcosim(ssp, overrides, stop),
                "fmpy": fmpy.run(scenario["settings"], stop, step),
            }
            for master, run in runs.items():
                results[master][name] = run
            for c, v in masters.SIGNALS + masters.INTEGER_SIGNALS:
                col = masters.column(c, v)
                agreement.append({
                    "scenario": name,
                    "signal": col,
                    "fmpy_vs_libcosim": relative_difference(runs["fmpy"][col],
                                                            runs["libcosim"][col]),
                    "libcosim_ssp_vs_osp": relative_difference(runs["libcosim_ssp"][col],
                                                               runs["libcosim"][col]),
                })
            metrics.append(metrics_row(scenario, runs))
            worst = max(a["fmpy_vs_libcosim"] for a in agreement if a["scenario"] == name)
            print(f"  {name:<22} libcosim {runs['libcosim'].wall_s:.2f} s (.ssp "
                  f"{runs['libcosim_ssp'].wall_s:.2f} s), FMPy {runs['fmpy'].wall_s:.2f} s; "
                  f"FMPy vs libcosim: {worst:.1e} (worst relative difference)", flush=True)
        for scenario in spec["scenarios"]:
            if scenario["mode"] == COUPLING_MODE:
                coupling += coupling_error(fmpy, scenario, stop)
    write_runs(directory / "results_libcosim.csv", results["libcosim"])
    write_runs(directory / "results_fmpy.csv", results["fmpy"])
    write_rows(directory / "metrics.csv", metrics)
    write_rows(directory / "agreement.csv", agreement)
    write_rows(directory / "coupling_error.csv", coupling)
    print(f"  runner: {time.perf_counter() - started:.1f} s in all")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(pathlib.Path(sys.argv[1])))
