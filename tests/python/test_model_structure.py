"""ModelStructure dependencies, checked against finite differences of the FMU itself.

Masters that sort the connection graph (libcosim, OMSimulator, SSP tools) read each output's
`dependencies`: without them every output depends on every input, and coupling the car's tire
loads with a driveline's speed looks like an algebraic loop. So each declared dependency must be
real (the unknown changes when that known is perturbed, at some operating point, in some damper
mode) and each undeclared one must be absent (the unknown is bit-identical when the known is
perturbed, at every point and in every mode). The declared `dependenciesKind` is checked where
it promises structure: a `constant` factor is the same everywhere and for other parameter
values, a `tunable` or `fixed` factor the same at every operating point of one parameter set.
"""

from __future__ import annotations

from ctypes import POINTER

import numpy as np
import pytest

from fmpy.fmi2 import FMU2Model, fmi2Real

MODES = (1, 2, 3)  # passive, semi_active, self_tuning
# A second vehicle, so a factor declared `constant` is shown not to move with the parameters.
OTHER_CAR = {"sprung_mass": 1500.0, "cg_to_front_axle": 1.3, "tire_stiffness_front": 150000.0,
             "tire_damping_rear": 200.0, "pitch_inertia": 2400.0}
# Absolute perturbation per kind of known: far above round-off of the value, far below any
# change of regime (a 1 mm road segment, actuator saturation).
STEP = {"state": 1e-7, "distance_travelled": 1e-6, "vehicle_speed": 1e-5, "pitch_moment": 1e-3,
        "time": 1e-6, "road_height_input_front": 1e-7, "road_height_input_rear": 1e-7}
# road_profile = 3 reads the road heights from the inputs: their dependencies show only there.
ROAD_INPUTS = {"road_profile": 3}
# Central differences of a function that is linear in the known are exact up to round-off:
# values up to ~1e4 (tire loads, N) over steps of 1e-7 leave ~1e-8 relative; 1e-6 is safe and
# still far below any real change of a factor (a 10 % parameter change moves it by 1e-1).
KIND_RTOL = 1e-6
# Parameter sets probed: each a group for the `fixed`/`tunable` kinds.
LABELS = (("default", {}), ("other car", OTHER_CAR), ("road inputs", ROAD_INPUTS),
          ("other car on road inputs", {**OTHER_CAR, **ROAD_INPUTS}))


def _operating_points():
    """States, inputs and time at which the unknowns are probed: both wheels on and off the
    bump (0.1 m sine from 1.0 to 1.6 m; rear wheel 2.7 m behind), moving, pitched, with comfort
    integrals and filter states away from zero, small enough that the actuator does not saturate."""
    rng = np.random.default_rng(20261217)
    points = []
    for distance in (1.2504, 4.0003, 1.4507):
        x = np.empty(20)
        x[0:4] = rng.normal(0.0, 2e-3, 4)     # z, θ, zu1, zu2
        x[4:8] = rng.normal(0.0, 2e-2, 4)     # their rates
        x[8] = distance
        x[9] = 0.4                             # ∫z̈² dt
        x[10:18] = rng.normal(0.0, 1e-2, 8)    # Wk filter
        x[18:20] = (0.3, 0.05)                 # ∫a_w² dt, ∫a_w⁴ dt
        points.append((x, {"vehicle_speed": float(rng.uniform(5.0, 20.0)),
                           "pitch_moment": float(rng.normal(0.0, 300.0)),
                           "road_height_input_front": float(rng.normal(0.0, 2e-3)),
                           "road_height_input_rear": float(rng.normal(0.0, 2e-3))}, 2.0))
    return points


class _Probe:
    """One ME instance in continuous-time mode, evaluated at chosen states, inputs and time."""

    def __init__(self, unzipped, md, vr, mode, params):
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=str(unzipped),
                             modelIdentifier=md.modelExchange.modelIdentifier,
                             instanceName=f"structure{mode}")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.setInteger([vr["damper_mode"]], [mode])
        for name, value in params.items():
            if isinstance(value, int):
                self.fmu.setInteger([vr[name]], [value])
            else:
                self.fmu.setReal([vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        while self.fmu.newDiscreteStates()[0]:
            pass
        self.fmu.enterContinuousTimeMode()
        self.vr = vr
        self.x = np.zeros(20)
        self._px = self.x.ctypes.data_as(POINTER(fmi2Real))

    def values(self, x, inputs, t, unknowns):
        self.x[:] = x
        self.fmu.setTime(t)
        self.fmu.setContinuousStates(self._px, len(self.x))
        for name, value in inputs.items():
            self.fmu.setReal([self.vr[name]], [value])
        return np.array(self.fmu.getReal([self.vr[u] for u in unknowns]))

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        self.fmu.freeLibrary()


def _structure(md):
    """unknown name -> {known name: kind} from ModelStructure Outputs and Derivatives."""
    declared = {}
    for unknown in list(md.outputs) + list(md.derivatives):
        assert unknown.dependencies is not None, \
            f"{unknown.variable.name} declares no dependencies (= depends on everything)"
        kinds = unknown.dependenciesKind or ["dependent"] * len(unknown.dependencies)
        deps = {d.name: k for d, k in zip(unknown.dependencies, kinds)}
        previous = declared.setdefault(unknown.variable.name, deps)
        assert previous == deps, f"{unknown.variable.name} is declared twice, differently"
    return declared


def _knowns(md):
    """(name, how to perturb it): the states in state-vector order, the inputs and time."""
    states = [d.variable.derivative.name for d in md.derivatives]
    knowns = [(s, ("state", i)) for i, s in enumerate(states)]
    knowns += [(v.name, ("input", v.name)) for v in md.modelVariables if v.causality == "input"]
    knowns.append(("time", ("time", None)))
    return knowns


def _perturbed(point, how, name, sign):
    x, inputs, t = point
    x, inputs = x.copy(), dict(inputs)
    kind, key = how
    h = sign * _step(name)
    if kind == "state":
        x[key] += h
    elif kind == "input":
        inputs[key] += h
    else:
        t += h
    return x, inputs, t


def _step(name):
    """The perturbation of known `name`: its own entry in STEP, else the one for states."""
    return STEP.get(name, STEP["state"])


def _slopes(probe, unknowns, knowns, points):
    """slopes[p][k] = (f(+h) − f(−h)) / 2h and changed[p][k] = any bit of f moved, per unknown."""
    slopes, changed = [], []
    for point in points:
        base = probe.values(*point, unknowns)
        s_row, c_row = {}, {}
        for name, how in knowns:
            up = probe.values(*_perturbed(point, how, name, +1), unknowns)
            down = probe.values(*_perturbed(point, how, name, -1), unknowns)
            s_row[name] = (up - down) / (2 * _step(name))
            c_row[name] = (up != base) | (down != base)
        slopes.append(s_row)
        changed.append(c_row)
    return slopes, changed


@pytest.fixture(scope="module")
def probed(unzipped, model_description, vr):
    """Slopes and change flags for every (parameter set, mode, point, known, unknown)."""
    declared = _structure(model_description)
    unknowns = sorted(declared)
    knowns = _knowns(model_description)
    points = _operating_points()
    results = {}
    for label, params in LABELS:
        for mode in MODES:
            probe = _Probe(unzipped, model_description, vr, mode, params)
            try:
                results[label, mode] = _slopes(probe, unknowns, knowns, points)
            finally:
                probe.free()
    return declared, unknowns, [k for k, _ in knowns], results


def test_every_output_and_derivative_declares_its_dependencies(model_description):
    declared = _structure(model_description)
    outputs = {v.name for v in model_description.modelVariables if v.causality == "output"}
    assert outputs <= set(declared)
    assert len(declared) > len(outputs)  # the derivatives too


def test_declared_dependencies_are_exactly_the_real_ones(probed):
    declared, unknowns, knowns, results = probed
    spurious, missing = [], []
    for j, unknown in enumerate(unknowns):
        for known in knowns:
            moved = any(c[known][j] for _, changed in results.values() for c in changed)
            listed = known in declared[unknown]
            if listed and not moved:
                spurious.append(f"{unknown} <- {known}")
            if moved and not listed:
                missing.append(f"{unknown} <- {known}")
    assert not missing, "undeclared dependencies:\n  " + "\n  ".join(missing)
    assert not spurious, "declared but never seen:\n  " + "\n  ".join(spurious)


def test_tire_loads_do_not_depend_on_the_pitch_moment_so_a_driveline_makes_no_loop(probed):
    declared, _, _, _ = probed
    for side in ("front", "rear"):
        deps = declared[f"tire_load_{side}"]
        assert "pitch_moment" not in deps and "vehicle_speed" in deps


def test_declared_kinds_hold(probed):
    declared, unknowns, knowns, results = probed
    wrong = []
    for j, unknown in enumerate(unknowns):
        for known, kind in declared[unknown].items():
            if kind == "dependent":
                continue
            # constant: one factor everywhere; fixed/tunable: one factor per parameter set.
            groups = [list(results.values())] if kind == "constant" else \
                [[results[key] for key in results if key[0] == label] for label, _ in LABELS]
            for group in groups:
                factors = np.array([s[known][j] for slopes, _ in group for s in slopes])
                ref = factors[0]
                if not np.allclose(factors, ref, rtol=KIND_RTOL, atol=1e-9 * max(1.0, abs(ref))):
                    wrong.append(f"{unknown} <- {known} ({kind}): factors {factors.min():.9g} .. {factors.max():.9g}")
    assert not wrong, "\n  ".join(wrong)
