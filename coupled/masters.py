"""Two co-simulation masters for the half-car coupled with a driveline.

* libcosim (PyPI `libcosimpy`), loading the system files exactly as written by
  `cargo xtask coupled`: `OspSystemStructure.xml` (with both FMUs beside it) or the `.ssp`.
* FMPy: a fixed-step Jacobi master loop over the two FMUs, reading the system from the `.ssp`
  (FMPy's own `read_ssd`, which validates SystemStructure.ssd against the SSP 1.0 schema).

Why a master loop and not FMPy's `fmpy.ssp.simulation.simulate_ssp` (FMPy 0.3.32): that function
ignores the .ssd's ParameterBindings (it only applies a parameter set passed by the caller),
starts every connector at 0.0 instead of exchanging the FMUs' initial outputs (so the car's first
step would see vehicle_speed = 0 and the driveline tire loads of 0 N, i.e. no traction), records
the values after a step under the time at its start, accumulates time by repeated addition, and
cannot send input derivatives. It could neither agree with libcosim nor measure the coupling
error with `fmi2SetRealInputDerivatives`, so the loop below does what libcosim's fixed-step
algorithm does, call for call:

  1. instantiate; set the start values (parameters) in the Instantiated state;
  2. fmi2SetupExperiment(start), fmi2EnterInitializationMode; read the outputs;
  3. initial-value propagation, N = number of FMUs rounds: round 1 sets the start values again
     (libcosim's set cache still holds them) and reads; every later round sets each input to the
     output it is wired to, as read in the round before, and reads;
  4. set the inputs once more, fmi2ExitInitializationMode, read: these are the values at t0;
  5. each step: set every input to the output read at the end of the previous step (Jacobi: both
     FMUs step in parallel from the same communication point), fmi2DoStep(t_k, h), read.

Time is kept as libcosim keeps it, integer nanoseconds converted to seconds by one division
(t_k = k·h_ns / 1e9, and the step passed is t_{k+1} − t_k in doubles, libcosim's
`to_double_duration`), so both masters pass bit-identical times to the FMUs.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import tempfile
import time as wallclock
import zipfile

import numpy as np

# What every run records (the connected signals at both ends, then the ride figures), in order.
SIGNALS: list[tuple[str, str]] = [
    ("driveline", "vehicle_speed"),
    ("driveline", "pitch_moment"),
    ("car", "tire_load_front"),
    ("car", "tire_load_rear"),
    ("car", "vehicle_speed"),
    ("car", "pitch_moment"),
    ("driveline", "tire_load_front"),
    ("driveline", "tire_load_rear"),
    ("car", "body_pitch"),
    ("car", "body_heave_acceleration"),
    ("car", "body_pitch_acceleration"),
    ("car", "distance_travelled"),
    ("car", "road_height_front"),
    ("car", "road_height_rear"),
    ("driveline", "longitudinal_acceleration"),
    ("driveline", "distance"),
    ("driveline", "tire_force_front"),
    ("driveline", "tire_force_rear"),
    ("driveline", "drive_torque"),
    ("driveline", "brake_torque"),
]
# Integer variables recorded too: the damper mode the car reports it is running.
INTEGER_SIGNALS: list[tuple[str, str]] = [("car", "damper_mode")]

NS = 1_000_000_000  # libcosim's time unit per second
OBSERVER_BUFFER = 1_000_001  # samples per observed variable: 1000 s at 1 ms


def column(component: str, variable: str) -> str:
    """The CSV column name of a signal."""
    return f"{component}.{variable}"


def steps_ns(step: float) -> int:
    """A communication step in integer nanoseconds, as libcosim holds it."""
    ns = round(step * NS)
    if ns <= 0 or abs(ns / NS - step) > 1e-15:
        raise ValueError(f"step {step} s is not a whole number of nanoseconds")
    return ns


@dataclasses.dataclass
class Run:
    """One coupled run: time and every recorded signal, plus the wall time it took."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    wall_s: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


# ---------------------------------------------------------------------------------------------
# libcosim


def _libcosim_variables(execution, index: int) -> dict[str, tuple[int, int]]:
    """name -> (value reference, libcosim type code) of one slave."""
    return {
        v.name.decode(): (v.reference, v.type) for v in execution.slave_variables(index)
    }


def _read_series(observer, index: int, ref: int, kind):
    """Every sample of one observed variable, as (time points in ns, values), step 0 first.

    libcosimpy 0.0.6 trims a result by the number of zero step numbers in it, so the sample of
    step 0 costs the last one of the read that includes it; reading on from the step after the
    last one that arrived, until a read brings none, makes that harmless.
    """
    from libcosimpy.CosimEnums import CosimVariableType

    read = (observer.time_series_real_samples if kind == CosimVariableType.REAL
            else observer.time_series_integer_samples)
    times, steps, values = [], [], []
    while True:
        t, k, v = read(index, ref, from_step=steps[-1] + 1 if steps else 0, sample_count=4096)
        if not v:
            break
        times.extend(t)
        steps.extend(k)
        values.extend(v)
    if steps != list(range(len(steps))):
        raise RuntimeError("libcosim's time series is not every step from 0 (buffer too small?)")
    return np.array(times, dtype=np.int64), np.array(values, dtype=float)


def run_libcosim(system_file: pathlib.Path, settings: list[dict] | None, stop_time: float,
                 step: float | None = None) -> Run:
    """Runs the system through libcosim's fixed-step algorithm.

    system_file: OspSystemStructure.xml (or its directory) or a .ssp. settings: parameter
    values to set on top of the file's own (None: the file's values alone). step: only for the
    .ssp, overriding its DefaultExperiment annotation; the OSP file always carries its own.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    # libcosim logs at debug level by default: every XML element the FMI Library parses.
    log_output_level(CosimLogLevel.WARNING)
    started = wallclock.perf_counter()
    path = pathlib.Path(system_file)
    if path.suffix == ".ssp":
        execution = (CosimExecution.from_ssp_file(str(path)) if step is None
                     else CosimExecution.from_ssp_file(str(path), step_size=steps_ns(step)))
    else:
        if step is not None:
            raise ValueError("the OSP file carries its own BaseStepSize")
        execution = CosimExecution.from_osp_config_file(str(path))
    slaves = {}
    for name in {c for c, _ in SIGNALS + INTEGER_SIGNALS}:
        index = execution.slave_index_from_instance_name(name)
        if index is None:
            raise RuntimeError(f"{path}: libcosim has no simulator called {name}")
        slaves[name] = (index, _libcosim_variables(execution, index))

    for s in settings or []:
        index, variables = slaves[s["component"]]
        if s["variable"] not in variables:
            raise RuntimeError(f"libcosim does not expose {s['component']}.{s['variable']} "
                               "(an FMI Enumeration is ignored by libcosim)")
        ref, _ = variables[s["variable"]]
        ok = (execution.integer_initial_value(index, ref, int(s["value"]))
              if s["type"] == "Integer"
              else execution.real_initial_value(index, ref, float(s["value"])))
        if not ok:
            raise RuntimeError(f"libcosim refused {s['component']}.{s['variable']} = {s['value']}")

    # The default buffer keeps only the last 10,000 samples; give it room for every step.
    observer = CosimObserver.create_time_series(buffer_size=OBSERVER_BUFFER)
    execution.add_observer(observer)
    observed = []
    for kind, signals in ((CosimVariableType.REAL, SIGNALS),
                          (CosimVariableType.INTEGER, INTEGER_SIGNALS)):
        for c, v in signals:
            index, variables = slaves[c]
            if v not in variables:
                raise RuntimeError(f"libcosim does not expose {c}.{v}")
            ref, _ = variables[v]
            if not observer.start_time_series(index, ref, kind):
                raise RuntimeError(f"libcosim cannot observe {c}.{v}")
            observed.append((c, v, index, ref, kind))
    if not execution.simulate_until(round(stop_time * NS)):
        raise RuntimeError(f"libcosim failed: {execution.status()}")
    n = execution.status().current_time  # ns reached
    columns, times = {}, None
    for c, v, index, ref, kind in observed:
        t, values = _read_series(observer, index, ref, kind)
        if times is None:
            times = t
        elif not np.array_equal(times, t):
            raise RuntimeError(f"libcosim: {c}.{v} was sampled at other times")
        columns[column(c, v)] = values
    if times[-1] != n:
        raise RuntimeError(f"libcosim: last sample at {times[-1]} ns, stopped at {n} ns")
    return Run(times / NS, columns, wallclock.perf_counter() - started)


# ---------------------------------------------------------------------------------------------
# FMPy


class _Fmu:
    """One FMU of the system in the FMPy master."""

    def __init__(self, name: str, fmu_path: pathlib.Path, workdir: pathlib.Path, bindings):
        from fmpy import extract, read_model_description

        self.name = name
        self.md = read_model_description(str(fmu_path))
        if self.md.coSimulation is None:
            raise RuntimeError(f"{fmu_path} has no Co-Simulation interface")
        self.unzipdir = extract(str(fmu_path), unzipdir=str(workdir / name))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.bindings = bindings  # [(name, type, text value)] from the .ssd
        self.interpolates = bool(self.md.coSimulation.canInterpolateInputs)
        # Real inputs that may not go negative (min = 0), by value reference.
        self.non_negative = {v.valueReference for v in self.md.modelVariables
                             if v.type == "Real" and v.causality == "input"
                             and v.min is not None and float(v.min) == 0.0}
        self.slave = None

    def vr(self, name: str) -> int:
        if name not in self.vars:
            raise RuntimeError(f"{self.name} has no variable {name}")
        return self.vars[name].valueReference

    def instantiate(self):
        from fmpy.fmi2 import FMU2Slave

        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=self.name)
        self.slave.instantiate()

    def set_values(self, values: list[tuple[str, str, float]]):
        """Sets (name, 'Real'|'Integer', value) one by one, in order (as libcosim does per type)."""
        reals = [(self.vr(n), float(x)) for n, t, x in values if t == "Real"]
        ints = [(self.vr(n), int(float(x))) for n, t, x in values if t == "Integer"]
        if reals:
            self.slave.setReal([r for r, _ in reals], [x for _, x in reals])
        if ints:
            self.slave.setInteger([r for r, _ in ints], [x for _, x in ints])

    def free(self):
        if self.slave is not None:
            self.slave.terminate()
            self.slave.freeInstance()
            self.slave = None


class FmpyMaster:
    """A fixed-step Jacobi master over the FMUs of an .ssp, reproducing libcosim's order."""

    def __init__(self, ssp_path: pathlib.Path):
        from fmpy.ssp.ssd import read_ssd

        self.ssd = read_ssd(str(ssp_path))  # validates against the SSP 1.0 schema
        self.workdir = pathlib.Path(tempfile.mkdtemp(prefix="coupled-fmpy-"))
        with zipfile.ZipFile(ssp_path) as z:
            z.extractall(self.workdir / "ssp")
        self.fmus: dict[str, _Fmu] = {}
        for comp in self.ssd.system.elements:
            bindings = []
            for binding in comp.parameterBindings:
                for pset in binding.parameterValues:
                    bindings += [(p.name, p.type, p.value) for p in pset.parameters]
            self.fmus[comp.name] = _Fmu(comp.name, self.workdir / "ssp" / comp.source,
                                        self.workdir / "fmus", bindings)
        # (from fmu, output vr) -> (to fmu, input name), from the .ssd's connections
        self.wires = [(c.startElement, c.startConnector, c.endElement, c.endConnector)
                      for c in self.ssd.system.connections]
        for a, av, b, bv in self.wires:
            self.fmus[a].vr(av), self.fmus[b].vr(bv)  # every end must exist
        self.n_fmus = len(self.fmus)

    def close(self):
        for f in self.fmus.values():
            f.free()
        shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _read(self, real_vrs, int_vrs) -> dict[str, list]:
        out = {}
        for name, f in self.fmus.items():
            out[name] = (f.slave.getReal(real_vrs[name]) if real_vrs[name] else [],
                         f.slave.getInteger(int_vrs[name]) if int_vrs[name] else [])
        return out

    def run(self, settings: list[dict] | None, stop_time: float, step: float,
            derivatives: bool = False) -> Run:
        """One coupled run. derivatives: send each input of an FMU that declares
        canInterpolateInputs its first time derivative, (y_k − y_{k−1})/h from the last two
        outputs it is wired to (zero at the first step); otherwise inputs are held (ZOH)."""
        started = wallclock.perf_counter()
        h_ns = steps_ns(step)
        n = round(stop_time * NS) // h_ns
        values = {name: [(p, t, x) for p, t, x in f.bindings] for name, f in self.fmus.items()}
        for s in settings or []:
            values[s["component"]].append((s["variable"], s["type"], s["value"]))
        # Read lists: every recorded signal plus every wired output, per FMU.
        real_names = {name: [] for name in self.fmus}
        for c, v in SIGNALS:
            real_names[c].append(v)
        for a, av, _, _ in self.wires:
            if av not in real_names[a]:
                real_names[a].append(av)
        int_names = {name: [] for name in self.fmus}
        for c, v in INTEGER_SIGNALS:
            int_names[c].append(v)
        real_vrs = {k: [self.fmus[k].vr(v) for v in vs] for k, vs in real_names.items()}
        int_vrs = {k: [self.fmus[k].vr(v) for v in vs] for k, vs in int_names.items()}
        where = {k: {v: i for i, v in enumerate(vs)} for k, vs in real_names.items()}

        def routed(read):
            """Inputs per FMU: [(input vr, value)], from the outputs just read."""
            out = {name: [] for name in self.fmus}
            for a, av, b, bv in self.wires:
                out[b].append((self.fmus[b].vr(bv), read[a][0][where[a][av]]))
            return out

        def set_inputs(inputs, previous=None):
            for name, pairs in inputs.items():
                if pairs:
                    self.fmus[name].slave.setReal([r for r, _ in pairs], [x for _, x in pairs])
                if previous is not None and self.fmus[name].interpolates and pairs:
                    self._set_derivatives(name, pairs, previous[name], h_ns / NS)

        rows_r = {name: np.empty((n + 1, len(real_vrs[name]))) for name in self.fmus}
        rows_i = {name: np.empty((n + 1, len(int_vrs[name]))) for name in self.fmus}

        def record(k, read):
            for name in self.fmus:
                rows_r[name][k] = read[name][0]
                rows_i[name][k] = read[name][1]

        try:
            for name, f in self.fmus.items():
                f.instantiate()
                f.set_values(values[name])
            for f in self.fmus.values():
                f.slave.setupExperiment(startTime=0.0)
                f.slave.enterInitializationMode()
            read = self._read(real_vrs, int_vrs)
            for name, f in self.fmus.items():
                f.set_values(values[name])
            read = self._read(real_vrs, int_vrs)
            for _ in range(1, self.n_fmus):
                set_inputs(routed(read))
                read = self._read(real_vrs, int_vrs)
            set_inputs(routed(read))
            for f in self.fmus.values():
                f.slave.exitInitializationMode()
            read = self._read(real_vrs, int_vrs)
            record(0, read)
            previous = None
            for k in range(n):
                inputs = routed(read)
                # Derivatives need two outputs; the first step has one, so it sends zero.
                set_inputs(inputs, (previous or inputs) if derivatives else None)
                # libcosim's to_double_duration(h, t): the step is t_{k+1} − t_k in doubles,
                # so the FMUs land on exactly the next communication point.
                t, t_next = (k * h_ns) / NS, ((k + 1) * h_ns) / NS
                for f in self.fmus.values():
                    status = f.slave.doStep(currentCommunicationPoint=t,
                                            communicationStepSize=t_next - t)
                    if status not in (None, 0):
                        raise RuntimeError(f"{f.name}: fmi2DoStep at t = {t} returned {status}")
                previous = inputs
                read = self._read(real_vrs, int_vrs)
                record(k + 1, read)
        finally:
            for f in self.fmus.values():
                f.free()
        columns = {}
        for c, v in SIGNALS:
            columns[column(c, v)] = rows_r[c][:, where[c][v]].copy()
        for c, v in INTEGER_SIGNALS:
            columns[column(c, v)] = rows_i[c][:, int_names[c].index(v)].copy()
        time = np.arange(n + 1, dtype=np.int64) * h_ns / NS
        return Run(time, columns, wallclock.perf_counter() - started)

    def _set_derivatives(self, name, now, before, h):
        """First derivatives of `name`'s inputs from two successive values of what feeds them.

        A speed must not be extrapolated below zero over the step (the car refuses a ramp that
        would reverse it), so its falling rate is limited to reaching 0 at the step's end.
        """
        f = self.fmus[name]
        vrs, ders = [], []
        for (vr, x), (_, x_before) in zip(now, before):
            d = (x - x_before) / h
            if vr in f.non_negative:
                d = max(d, -x / h)
            vrs.append(vr)
            ders.append(d)
        f.slave.setRealInputDerivatives(vrs, [1] * len(vrs), ders)
