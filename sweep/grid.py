"""The grid of a sweep: `--set name=values` parsed, checked against modelDescription.xml and
enumerated in grid order (first axis slowest). The same rules as xtask/src/sweep/grid.rs, so
both sweeps run the same points with bit-identical values."""

from __future__ import annotations

import dataclasses
import decimal
import itertools
import math
import re

# Most runs a grid may hold (xtask's MAX_RUNS).
MAX_RUNS = 10_000_000
# `stop` counts as on the grid when within 1e-9 of a step of start + k*step (xtask's ON_GRID).
ON_GRID = 1e-9
# Relative slack with which stop time / step must be a whole number of steps.
WHOLE_STEPS = 1e-9

# What Rust's str::parse::<f64> and ::<i32> accept for finite numbers (Python's float() and
# int() also take `1_000` and surrounding blanks, which xtask refuses).
_REAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_INTEGER = re.compile(r"[+-]?\d+")
I32 = (-(2**31), 2**31 - 1)


class GridError(ValueError):
    """A grid the model cannot run, with the reason for a person."""


@dataclasses.dataclass(frozen=True)
class Setting:
    """One `--set` argument: a name and either a list or a (start, stop, step) range."""
    name: str
    items: tuple[str, ...] | None = None
    range: tuple[str, str, str] | None = None


@dataclasses.dataclass(frozen=True)
class Axis:
    """One dimension: the variable, its value reference, FMI type and values in order."""
    name: str
    vr: int
    kind: str  # "Real" or "Integer"
    values: tuple


def parse_setting(arg: str) -> Setting:
    """Parses NAME=VALUES (a,b,c or start:stop:step)."""
    if "=" not in arg:
        raise GridError(f"--set `{arg}`: expected NAME=VALUES (a,b,c or start:stop:step)")
    name, spec = arg.split("=", 1)
    name, spec = name.strip(), spec.strip()
    if not name:
        raise GridError(f"--set `{arg}`: no variable name before `=`")
    if ":" in spec:
        parts = [p.strip() for p in spec.split(":")]
        if len(parts) != 3:
            raise GridError(f"--set {name}: range `{spec}` must be start:stop:step (three numbers)")
        return Setting(name, range=tuple(parts))
    items = tuple(s.strip() for s in spec.split(","))
    if any(not s for s in items):
        raise GridError(f"--set {name}: empty value in list `{spec}`")
    return Setting(name, items=items)


def _real(name: str, text: str) -> float:
    x = float(text) if _REAL.fullmatch(text) else math.nan
    if not math.isfinite(x):
        raise GridError(f"--set {name}: `{text}` is not a finite number")
    return x


def _integer(name: str, text: str) -> int:
    if not _INTEGER.fullmatch(text) or not I32[0] <= int(text) <= I32[1]:
        raise GridError(f"--set {name}: `{text}` is not an integer, and {name} is an Integer")
    return int(text)


def _check_range(name: str, step_positive: bool, ordered: bool) -> None:
    if not step_positive:
        raise GridError(f"--set {name}: the step of a range must be > 0")
    if not ordered:
        raise GridError(f"--set {name}: a range runs from low to high (start <= stop)")


def _check_count(name: str, count: float) -> None:
    if count > MAX_RUNS:
        raise GridError(f"--set {name}: {count:.0f} values, more than a sweep may hold ({MAX_RUNS})")


def real_values(s: Setting) -> list[float]:
    """Values for a Real variable: lists as written, ranges as start + k*step (no running sum)."""
    if s.items is not None:
        return [_real(s.name, t) for t in s.items]
    a, b, h = (_real(s.name, t) for t in s.range)
    _check_range(s.name, h > 0.0, a <= b)
    last = math.floor((b - a) / h + ON_GRID)
    _check_count(s.name, last + 1)
    return [a + float(k) * h for k in range(last + 1)]


def integer_values(s: Setting) -> list[int]:
    """Values for an Integer variable."""
    if s.items is not None:
        return [_integer(s.name, t) for t in s.items]
    a, b, h = (_integer(s.name, t) for t in s.range)
    _check_range(s.name, h > 0, a <= b)
    last = (b - a) // h
    _check_count(s.name, last + 1)
    return [a + k * h for k in range(last + 1)]


def _unsweepable(v) -> str | None:
    settable = ((v.causality == "parameter" and v.variability in ("fixed", "tunable"))
                or v.causality == "input")
    if not settable:
        return (f"{v.name} is a {v.variability} {v.causality} variable; "
                "a sweep sets parameters and inputs only")
    if v.type not in ("Real", "Integer"):
        return f"{v.name} is a {v.type}; a sweep sets Real and Integer variables only"
    return None


def _check_bounds(v, values) -> None:
    unit = f" {v.unit}" if v.unit else ""
    lo = float(v.min) if v.min is not None else None
    hi = float(v.max) if v.max is not None else None
    for x in values:
        if lo is not None and x < lo:
            raise GridError(f"--set {v.name}: {text(x)}{unit} is below its declared min "
                            f"{text(lo)}{unit}")
        if hi is not None and x > hi:
            raise GridError(f"--set {v.name}: {text(x)}{unit} is above its declared max "
                            f"{text(hi)}{unit}")


def build(settings: list[Setting], model_description) -> list[Axis]:
    """The axes of `settings` on an FMPy model description, checked as xtask checks them."""
    by_name = {v.name: v for v in model_description.modelVariables}
    axes: list[Axis] = []
    for s in settings:
        v = by_name.get(s.name)
        if v is None:
            names = ", ".join(x.name for x in model_description.modelVariables
                              if _unsweepable(x) is None)
            raise GridError(f"--set {s.name}: no such variable in modelDescription.xml; "
                            f"a sweep can set: {names}")
        why = _unsweepable(v)
        if why:
            raise GridError(f"--set {s.name}: {why}")
        if any(a.name == s.name for a in axes):
            raise GridError(f"--set {s.name}: given twice")
        values = integer_values(s) if v.type == "Integer" else real_values(s)
        _check_bounds(v, values)
        axes.append(Axis(s.name, int(v.valueReference), v.type, tuple(values)))
    if math.prod(len(a.values) for a in axes) > MAX_RUNS:
        raise GridError(f"the grid holds more than {MAX_RUNS} runs")
    return axes


def points(axes: list[Axis]):
    """Every run's values, in grid order (the first axis varies slowest)."""
    return list(itertools.product(*(a.values for a in axes)))


def rust_round(x: float) -> int:
    """Rust's f64::round for x >= 0: half away from zero (Python's round() goes to even)."""
    r = math.floor(x)
    return r + 1 if x - r >= 0.5 else r


def steps(stop_time: float, step: float) -> int:
    """Communication steps of a run (xtask's runner::steps)."""
    return max(1, rust_round(stop_time / step))


def check_timing(stop_time: float, step: float) -> None:
    """Both positive and finite, stop time a whole number of steps (as xtask requires)."""
    for flag, x in (("--stop-time", stop_time), ("--step", step)):
        if not (math.isfinite(x) and x > 0.0):
            raise GridError(f"{flag} `{x}`: expected a positive number of seconds")
    n = stop_time / step
    if abs(n - rust_round(n)) > WHOLE_STEPS * rust_round(n):
        raise GridError(f"--stop-time {text(stop_time)} is not a whole number of --step "
                        f"{text(step)} (stop time / step = {text(n)})")


def text(x) -> str:
    """x as xtask writes it: an int as is, a float in Rust's `{}` form (shortest digits that
    read back to the same float, no exponent: 1500, 0.25, 0.0000001, NaN, inf)."""
    if isinstance(x, int):
        return str(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0.0:
        return "-0" if math.copysign(1.0, x) < 0 else "0"
    # repr() gives the shortest round-trip digits; Decimal lays them out without an exponent.
    sign, digits, exponent = decimal.Decimal(repr(x)).as_tuple()
    ds = "".join(map(str, digits)).rstrip("0")
    exponent += len(digits) - len(ds)
    if exponent >= 0:
        body = ds + "0" * exponent
    else:
        point = len(ds) + exponent
        body = ds[:point] + "." + ds[point:] if point > 0 else "0." + "0" * -point + ds
    return ("-" if sign else "") + body


def describe(axes: list[Axis], i: int, point) -> str:
    """Run i for a person: `run 7 (damper_mode=3, vehicle_speed=2.75)`."""
    return f"run {i} (" + ", ".join(f"{a.name}={text(v)}" for a, v in zip(axes, point)) + ")"
