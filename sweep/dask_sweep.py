"""`cargo xtask sweep` on a Dask cluster: the same grid syntax, the same runs of the same .fmu
(FMPy, the same FMI calls in the same order), the same metrics and the same metrics.csv,
value for value.

    python sweep/dask_sweep.py --set damper_mode=1,3 --set vehicle_speed=2.5:27.5:0.25 \\
        [--stop-time 5] [--step 1e-3] [--fmu target/fmu/HalfCarSuspension.fmu] \\
        [--out target/sweep-dask] [--scheduler tcp://host:8786 | --workers N] [--chunk N]

Without --scheduler it starts a LocalCluster of --workers processes (default: the cores)
talking TCP on 127.0.0.1. With --scheduler the workers need FMPy (the same version gives
the same call sequence); the sweep's own code is uploaded to them.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import math
import os
import pathlib
import sys
import tempfile
import time
import zipfile

if __package__ in (None, ""):
    # Run as a script: import the `sweep` package from the workspace root, and not its modules
    # (grid, table, ...) as top-level names from this directory.
    _here = str(pathlib.Path(__file__).resolve().parent)
    sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from sweep import grid, table, tasks  # noqa: E402

WORKSPACE = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_FMU = WORKSPACE / "target" / "fmu" / "HalfCarSuspension.fmu"
DEFAULT_OUT = WORKSPACE / "target" / "sweep-dask"
CSV_FILE = "metrics.csv"
# Shortest interval between two progress lines: on a terminal, in a log file (s).
TTY_EVERY, LOG_EVERY = 0.25, 10.0


def parse_args(argv):
    p = argparse.ArgumentParser(prog="dask_sweep.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUES",
                   help="a,b,c or start:stop:step (stop included when on the grid); repeat")
    p.add_argument("--stop-time", type=float, default=5.0, help="simulated time per run, s")
    p.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    p.add_argument("--fmu", type=pathlib.Path, default=DEFAULT_FMU)
    p.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT,
                   help="directory of metrics.csv")
    p.add_argument("--scheduler", help="address of a running scheduler, e.g. tcp://host:8786")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes of the LocalCluster (without --scheduler)")
    p.add_argument("--chunk", type=int, default=0,
                   help="runs per task (default: about 8 tasks per worker, at most 100 runs)")
    return p.parse_args(argv)


def prepare(args):
    """The checked grid: (axes, points, fmu bytes). Raises grid.GridError before any run."""
    import fmpy
    settings = [grid.parse_setting(s) for s in args.set]
    grid.check_timing(args.stop_time, args.step)
    if not args.fmu.is_file():
        raise grid.GridError(f"--fmu {args.fmu}: no such file (run `cargo xtask fmu`)")
    axes = grid.build(settings, fmpy.read_model_description(str(args.fmu)))
    return axes, grid.points(axes), args.fmu.read_bytes()


def _package_zip(directory: str) -> str:
    """The `sweep` package as a zip, for Client.upload_file (it goes on the workers' path)."""
    path = os.path.join(directory, "halfcar_sweep.zip")
    here = pathlib.Path(__file__).resolve().parent
    with zipfile.ZipFile(path, "w") as z:
        for f in sorted(here.glob("*.py")):
            z.write(f, f"sweep/{f.name}")
    return path


@contextlib.contextmanager
def client_for(args):
    """A Client on --scheduler, or on a LocalCluster of --workers processes over TCP."""
    from dask.distributed import Client, LocalCluster
    if args.scheduler:
        with Client(args.scheduler) as client, tempfile.TemporaryDirectory() as d:
            client.upload_file(_package_zip(d))
            yield client
        return
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      protocol="tcp", host="127.0.0.1", dashboard_address=None) as cluster, \
            Client(cluster) as client:
        yield client


def chunks(points, size):
    """[(i, point), ...] slices of `size` runs, in grid order."""
    indexed = list(enumerate(points))
    return [indexed[k:k + size] for k in range(0, len(indexed), size)]


def _progress(done, total, failed, started):
    t = time.perf_counter() - started
    rate = done / max(t, 1e-9)
    eta = (total - done) / max(rate, 1e-9)
    fail = f", {failed} failed" if failed else ""
    return (f"  dask sweep: {done}/{total} runs{fail}, {rate:.1f} runs/s, {t:.1f} s elapsed, "
            f"~{eta:.1f} s left")


def run(client, axes, points, fmu_bytes, stop_time, step, chunk=0):
    """Every run on the cluster; returns ([(metrics, error)] in grid order, wall time in s)."""
    from dask.distributed import as_completed
    workers = max(1, len(client.scheduler_info()["workers"]))
    size = chunk or max(1, min(100, math.ceil(len(points) / (8 * workers))))
    digest = hashlib.sha256(fmu_bytes).hexdigest()
    started = time.perf_counter()
    [fmu_future] = client.scatter([fmu_bytes], broadcast=True)
    futures = [client.submit(tasks.run_chunk, digest, fmu_future, axes, c, stop_time, step,
                             pure=False)
               for c in chunks(points, size)]
    outcomes = [None] * len(points)
    tty = sys.stderr.isatty()
    every = TTY_EVERY if tty else LOG_EVERY
    done = failed = 0
    shown = time.perf_counter()
    for future in as_completed(futures):
        for i, row, error in future.result():
            outcomes[i] = (row, error)
            done += 1
            if error is not None:
                failed += 1
                print(f"dask sweep: {error}", file=sys.stderr)
        if time.perf_counter() - shown >= every:
            shown = time.perf_counter()
            print(("\r" if tty else "") + _progress(done, len(points), failed, started),
                  end="" if tty else "\n", file=sys.stderr, flush=True)
    if tty:
        print("\r" + _progress(done, len(points), failed, started), file=sys.stderr)
    return outcomes, time.perf_counter() - started


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        axes, points, fmu_bytes = prepare(args)
    except grid.GridError as e:
        print(f"dask_sweep: error: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    with client_for(args) as client:
        workers = len(client.scheduler_info()["workers"])
        print(f"dask sweep: {len(points)} runs of {grid.text(args.stop_time)} s at "
              f"{grid.text(args.step)} s steps through {args.fmu} on {workers} Dask workers "
              f"({client.scheduler.address}, ready in {time.perf_counter() - t0:.1f} s)")
        outcomes, wall = run(client, axes, points, fmu_bytes, args.stop_time, args.step,
                             args.chunk)
    args.out.mkdir(parents=True, exist_ok=True)
    csv = args.out / CSV_FILE
    csv.write_text(table.render(axes, points, outcomes))
    failed = sum(1 for _, e in outcomes if e is not None)
    print(f"dask sweep: {len(points)} runs in {wall:.2f} s ({len(points) / wall:.1f} runs/s on "
          f"{workers} workers), {failed} failed"
          f"{' (their rows carry the error)' if failed else ''}\n  metrics: {csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
