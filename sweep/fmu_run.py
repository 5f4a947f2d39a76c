"""Runs of the grid through the .fmu with FMPy's FMU2Slave, call for call as xtask's
runner::Runner::simulate does with the Rust `fmi` importer: instantiate (visible off,
logging on), set each grid value in axis order, fmi2SetupExperiment(no tolerance, 0,
stop time), enter and exit initialization mode, read the outputs, then fmi2DoStep(t_k,
t_k+1 - t_k) with t_k = stop*k/n and read after each step, fmi2Terminate, and fmi2Reset
before the next run (a failed run's instance is freed and a new one made)."""

from __future__ import annotations

import ctypes

from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2True)
from fmpy.fmi1 import calloc, free
from fmpy.logging import addLoggerProxy

from . import grid, metrics

# fmi2Status values from which a log message is kept (warning, discard, error, fatal).
_FMI2_WARNING = 1


class Instance:
    """One FMU instance for a sequence of runs; the FMU's warnings and errors are kept, so a
    failed run's row can say why."""

    def __init__(self, unzipped: str, model_description, name: str):
        self.md = model_description
        self.unzipped = unzipped
        self.name = name
        self.messages: list[str] = []
        vr = {v.name: v.valueReference for v in model_description.modelVariables}
        self.outputs = (ctypes.c_uint * len(metrics.SIGNALS))(*(vr[n] for n in metrics.SIGNALS))
        self.values = (ctypes.c_double * len(metrics.SIGNALS))()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # The FMU's logger call is variadic (`"%s", text`), which ctypes cannot take apart:
        # FMPy's native proxy formats the message before it reaches _log.
        addLoggerProxy(ctypes.byref(self.callbacks))
        self.fmu = FMU2Slave(guid=model_description.guid, unzipDirectory=unzipped,
                             modelIdentifier=model_description.coSimulation.modelIdentifier,
                             instanceName=name)
        self.live = False

    def _log(self, component, instance_name, status, category, message):
        if status >= _FMI2_WARNING:
            self.messages.append(message.decode("utf-8", "replace"))

    def _instantiate(self):
        if not self.live:
            self.fmu.instantiate(visible=False, callbacks=self.callbacks, loggingOn=True)
            self.live = True

    def _free(self):
        if self.live:
            self.fmu.freeInstance()
            self.live = False

    def run(self, axes, point, stop_time: float, step: float) -> list[float]:
        """The metrics of one run at `point` (one value per axis); raises on an FMU error."""
        self._instantiate()
        self.messages.clear()
        fmu, c = self.fmu, self.fmu.component
        for axis, value in zip(axes, point):
            if axis.kind == "Integer":
                fmu.setInteger([axis.vr], [value])
            else:
                fmu.setReal([axis.vr], [value])
        fmu.setupExperiment(tolerance=None, startTime=0.0, stopTime=stop_time)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        n = grid.steps(stop_time, step)
        outputs, values, count = self.outputs, self.values, len(metrics.SIGNALS)
        get_real, do_step = fmu.fmi2GetReal, fmu.fmi2DoStep
        # One flat list of every sample, split into columns at the end: the loop is the
        # Python side's cost, so it does as little as it can.
        samples: list[float] = []
        get_real(c, outputs, count, values)
        samples.extend(values)
        for k in range(n):
            t, t_next = stop_time * k / n, stop_time * (k + 1) / n
            do_step(c, t, t_next - t, fmi2True)
            get_real(c, outputs, count, values)
            samples.extend(values)
        fmu.terminate()
        time = [stop_time * k / n for k in range(n + 1)]
        columns = {name: samples[j::count] for j, name in enumerate(metrics.SIGNALS)}
        return metrics.compute(time, columns)

    def run_or_error(self, axes, i, point, stop_time, step):
        """(metrics, None) or (None, error text) for run i; the instance is reset after a
        run that succeeded and freed after one that failed."""
        try:
            row = self.run(axes, point, stop_time, step)
        except Exception as e:  # an FMU error is a row, not the end of the sweep
            self._free()
            why = "; ".join(self.messages)
            return None, f"{grid.describe(axes, i, point)}: {e}" + (f" ({why})" if why else "")
        try:
            self.fmu.reset()
        except Exception:
            self._free()
        return row, None

    def close(self):
        self._free()
        self.fmu.freeLibrary()


def run_chunk(unzipped: str, model_description, axes, chunk, stop_time, step, name):
    """Runs [(i, point), ...] on one instance; returns [(i, metrics or None, error or None)]."""
    inst = Instance(unzipped, model_description, name)
    try:
        return [(i, *inst.run_or_error(axes, i, point, stop_time, step)) for i, point in chunk]
    finally:
        inst.close()
