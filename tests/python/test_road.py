"""The road table (DESIGN 3.2): the packaged bump, and the road_table parameter."""

import numpy as np
import pytest

import fmpy

import reference as r
from fmu_helpers import COMPARED, MODES, RECORDED


def _read_table(path):
    rows = []
    header = None
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if header is None:
            header = line.strip()
            continue
        x, y = line.split(",")
        rows.append((float(x), float(y)))
    return header, np.array(rows)


def test_packaged_bump_is_the_papers_bump(unzipped):
    """resources/bump_road.csv samples 0.1 sin(pi (x-1)/0.6) on [1, 1.6] every 1 mm, 0 elsewhere.
    This is what justifies the reference's analytic road (chord error <= 3.4e-7 m)."""
    header, t = _read_table(unzipped / "resources" / "bump_road.csv")
    assert header == "distance_m,height_m"
    x, y = t[:, 0], t[:, 1]
    assert np.all(np.diff(x) > 0)
    on = (x >= 1.0) & (x <= 1.6)
    assert on.sum() == 601  # 1.000, 1.001, ..., 1.600
    assert np.max(np.diff(x[on])) <= 1e-3 + 1e-12
    np.testing.assert_allclose(y, r.road_height(x), rtol=0, atol=1e-12)


def _shifted_table(unzipped, tmp_path, shift):
    header, t = _read_table(unzipped / "resources" / "bump_road.csv")
    path = tmp_path / "shifted_bump.csv"
    lines = ["# the packaged bump moved %g m further down the road" % shift, header]
    lines += [f"{float(x) + shift!r},{float(y)!r}" for x, y in t]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("mode", list(MODES))
def test_road_table_absolute_path(fmu_run, unzipped, tmp_path, mode):
    """road_table = an absolute path. Metamorphic check: the bump moved 1 m further gives the
    same response 1 m / V = 0.09 s later (exactly 90 samples at 1 ms), and nothing before."""
    v = 40 / 3.6
    shift = 1.0
    lag = int(round(shift / v / 1e-3))
    assert abs(lag * 1e-3 - shift / v) < 1e-12
    table = _shifted_table(unzipped, tmp_path, shift)
    base = fmu_run("cs_1ms", MODES[mode], 40)
    moved = fmpy.simulate_fmu(str(unzipped), fmi_type="CoSimulation", output_interval=1e-3, start_time=0.0,
                              stop_time=5.0, output=list(RECORDED),
                              start_values={"damper_mode": MODES[mode], "vehicle_speed": v,
                                            "road_table": str(table)})
    for name in COMPARED:
        peak = np.max(np.abs(base[name]))
        # before the (moved) bump is seen by the preview or a wheel: at rest
        assert np.all(np.abs(moved[name][:lag]) <= 1e-12 * peak), name
        # after: the same response, delayed. Not bit-identical: the table knots now fall at other
        # places inside the FMU's internal steps, so its discretisation error (measured vs the
        # reference: ~1e-5 of the peak) differs; 1e-3 of the peak allows that and still fails
        # for a misplaced bump (a 1 mm shift of the road, 0.09 ms, is of order 1e-3 of the
        # peak in the wheel signals; a 1 ms lag is ~5 %).
        np.testing.assert_allclose(moved[name][lag:], base[name][:-lag], rtol=0, atol=1e-3 * peak,
                                   err_msg=name)


def test_missing_road_table_is_an_error(unzipped, model_description, vr, tmp_path):
    """A road_table that does not exist fails initialisation with a log naming the file."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    from fmu_helpers import make_callbacks
    missing = str(tmp_path / "no_such_road.csv")
    messages = []
    fmu = FMU2Slave(guid=model_description.guid, unzipDirectory=str(unzipped),
                    modelIdentifier=model_description.coSimulation.modelIdentifier, instanceName="road")
    fmu.instantiate(callbacks=make_callbacks(messages), loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        with pytest.raises(FMICallException) as info:
            fmu.setString([vr["road_table"]], [missing])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        assert info.value.status >= 3
        assert any("no_such_road.csv" in m[2] for m in messages if m[0] >= 3), messages
    finally:
        fmu.freeInstance()
