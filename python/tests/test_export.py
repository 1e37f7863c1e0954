"""pymagcal.export(): magcal export's conversion (apps/export.cpp, bound in the module). Each
file is parsed back and the firmware's own correction applied to raw readings, as
tests/test_export.cpp does (the formulas, with the source files they were read from:
docs/guide/autopilot-export.md), against magcal's W (raw - b); then the refusals and the bad
arguments, which must come back as a reason or a Python exception, never a crash."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import pymagcal
from conftest import FIELD, TRUTHS, directions, simulate

B = np.array([12.5, -33.0, 41.2])  # uT
W = np.array([[1.05, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])


def calibration(b=B, w=W, unit="uT", field=50.0, **extra):
    """A calibration dict as magcal fit writes it (the keys export reads)."""
    d = {"status": "ok", "hard_iron": list(map(float, b)), "correction": [list(map(float, r)) for r in w],
         "unit": unit, "field": field}
    d.update(extra)
    return {k: v for k, v in d.items() if v is not None}


def raw_readings(rng, n, b=B, w=W, field=50.0):
    """m = W^-1 B + b, |B| = field, directions over the sphere."""
    return (field * directions(rng, n)) @ np.linalg.inv(w).T + b


def corrected(m, b=B, w=W):
    return (m - b) @ w.T


def rotation_about(axis, deg):
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k


def parse_parm(text):
    """MAVProxy .parm: NAME VALUE per line (a comma read as a space), '#' comments."""
    out = {}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        assert len(fields) == 2, line
        assert fields[0] not in out
        out[fields[0]] = float(fields[1])
    return out


def parse_qgc(text):
    """QGroundControl .params: '#' comments, then vehicle, component, name, value, type (tabs)."""
    values, types = {}, {}
    assert "# Vehicle-Id Component-Id Name Value Type" in text.splitlines()
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        f = line.split("\t")
        assert len(f) == 5 and f[1] == "1" and f[4] in ("6", "9"), line
        if f[4] == "6":
            assert not any(c in f[3] for c in ".eE"), line
        values[f[2]], types[f[2]] = float(f[3]), int(f[4])
    return values, types


def parse_px4_shell(text):
    out = {}
    for line in text.splitlines():
        if line.startswith("echo "):
            continue
        param, set_, name, value = line.split()
        assert (param, set_) == ("param", "set")
        out[name] = float(value)
    return out


def ardupilot_correct(p, n, raw_mg):
    """AP_Compass_Backend::correct_field(): field = M (scale (raw + ofs)), M symmetric from DIA and
    ODI (ODI_X at (0,1), ODI_Y at (0,2), ODI_Z at (1,2)); a scale of 0 is no scaling."""
    g = lambda k: p["COMPASS_" + k]  # noqa: E731
    ofs = np.array([g(f"OFS{n}_{a}") for a in "XYZ"])
    m = np.array([[g(f"DIA{n}_X"), g(f"ODI{n}_X"), g(f"ODI{n}_Y")],
                  [g(f"ODI{n}_X"), g(f"DIA{n}_Y"), g(f"ODI{n}_Z")],
                  [g(f"ODI{n}_Y"), g(f"ODI{n}_Z"), g(f"DIA{n}_Z")]])
    v = raw_mg + ofs
    scale = g(f"SCALE{n}")
    if scale > 0:
        v = v * scale
    return v @ m.T


def px4_correct(p, index, raw_g):
    """calibration::Magnetometer::Correct() without a rotation: data = S (raw - off), XODIAG at
    (0,1), YODIAG at (0,2), ZODIAG at (1,2)."""
    c = f"CAL_MAG{index}_"
    off = np.array([p[c + a + "OFF"] for a in "XYZ"])
    s = np.array([[p[c + "XSCALE"], p[c + "XODIAG"], p[c + "YODIAG"]],
                  [p[c + "XODIAG"], p[c + "YSCALE"], p[c + "ZODIAG"]],
                  [p[c + "YODIAG"], p[c + "ZODIAG"], p[c + "ZSCALE"]]])
    return (raw_g - off) @ s.T


@pytest.mark.parametrize("index", [1, 2, 3])
def test_ardupilot_round_trip(rng, index):
    r = pymagcal.export(calibration(), "ardupilot", index=index)
    assert r.ok, r.reason
    p = parse_parm(r.text)
    n = "" if index == 1 else str(index)
    assert len(p) == 10 and p["COMPASS_SCALE" + n] == 1.0
    assert [q.name for q in r.params] == list(p)  # the params are the file's, in its order
    np.testing.assert_allclose([q.value for q in r.params], list(p.values()), rtol=1e-9)
    m = raw_readings(rng, 200)
    fw = ardupilot_correct(p, n, 10.0 * m) / 10.0  # uT -> mG and back
    assert np.max(np.linalg.norm(fw - corrected(m), axis=1)) < 1e-6 * 50.0


def test_px4_params_and_shell_round_trip(rng):
    r = pymagcal.export(calibration(), "px4", index=2, device_id=396809)
    assert r.ok, r.reason
    p, types = parse_qgc(r.text)
    assert p["CAL_MAG2_ID"] == 396809 and types["CAL_MAG2_ID"] == 6 and types["CAL_MAG2_XOFF"] == 9
    assert "CAL_MAG2_ROT" not in p  # left alone unless rotation= is given
    assert {q.name: q.integer for q in r.params}["CAL_MAG2_ID"] is True
    shell = pymagcal.export(calibration(), "px4-shell", index=2, device_id=396809)
    q = parse_px4_shell(shell.raise_for_status().text)
    assert q.keys() == p.keys()
    m = raw_readings(rng, 200)
    want = corrected(m)
    for params in (p, q):
        fw = px4_correct(params, 2, 0.01 * m) / 0.01  # uT -> G and back
        assert np.max(np.linalg.norm(fw - want, axis=1)) < 1e-6 * 50.0


def test_ros2_round_trip_3d_and_2d(rng):
    r = pymagcal.export(calibration(), "ros2", ros_node="/mag")
    assert r.ok and r.text.startswith("# magcal export") and "/mag:\n  ros__parameters:" in r.text
    v = {q.name: q.value for q in r.params}
    bt = np.array([v[f"hard_iron_offset_{a}"] for a in "xyz"])
    wt = np.array([[v[f"soft_iron_matrix_{i}{k}"] for k in range(3)] for i in range(3)])
    m = raw_readings(rng, 100)
    np.testing.assert_allclose((1e-6 * m - bt) @ wt.T / 1e-6, corrected(m), atol=1e-6 * 50.0)
    flat = pymagcal.export(calibration(b=[3.0, -4.0], w=np.eye(2)), "ros2")
    assert flat.ok and "dim: 2" in flat.text and len(flat.params) == 2 + 4


def test_a_fit_exports_as_its_dict_and_file(rng, tmp_path):
    """A Calibration from fit(unit=...), its dict and its JSON file give the same text."""
    a, b = TRUTHS["full"]
    cal = pymagcal.fit(simulate(rng, 800, a, b, FIELD, 0.05), field=FIELD, unit="uT")
    assert cal.ok and cal.unit == "uT"
    r = cal.export("ardupilot")
    assert r.ok, r.reason
    assert r.text == pymagcal.export(cal, "ardupilot").text
    np.testing.assert_allclose([q.value for q in r.params[:3]], -10.0 * cal.hard_iron, rtol=1e-12)
    d = calibration(cal.hard_iron, cal.correction, "uT", cal.field_strength)
    assert pymagcal.export(d, "ardupilot").text == r.text
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(d))
    assert pymagcal.export(path, "ardupilot").text == r.text
    assert pymagcal.export(str(path), "ardupilot").text == r.text
    # Without a unit: refused for ArduPilot until one is given.
    plain = pymagcal.fit(simulate(rng, 800, a, b, FIELD, 0.05), field=FIELD)
    assert plain.unit is None
    no_unit = plain.export()
    assert not no_unit.ok and "needs the data's unit" in no_unit.reason
    assert plain.export(unit="uT").ok


def test_refusals_are_values_and_raise_for_status():
    far = pymagcal.export(calibration(b=[12.5, -190.0, 41.2]), "ardupilot")  # 1900 mG
    assert not far.ok and far.text == "" and far.params == []
    assert "COMPASS_OFS_Y" in far.reason and "COMPASS_OFFS_MAX (1800 mG)" in far.reason
    with pytest.raises(pymagcal.ExportError, match="cannot export to ardupilot: COMPASS_OFS_Y") as e:
        far.raise_for_status()
    assert e.value.firmware == "ardupilot" and e.value.reason == far.reason
    assert pymagcal.export(calibration(b=[12.5, -190.0, 41.2]), ardupilot_offs_max=3000).ok

    rotated = calibration(w=rotation_about([0.2, -0.3, 1.0], 5.0) @ W)
    for to in ("ardupilot", "px4"):
        r = pymagcal.export(rotated, to)
        assert not r.ok and "rotation of 5 deg about (0.188, -0.282, 0.941)" in r.reason
        assert "standard rotation is ROTATION_NONE = 0, 5 deg away" in r.reason
    small = pymagcal.export(calibration(w=rotation_about([1, 0, 0], 0.05) @ W), "px4")
    assert small.ok and len(small.warnings) == 1 and "rotation of 0.05 deg" in small.warnings[0]
    assert "# warning: dropped a rotation" in small.text

    bf = pymagcal.export(calibration(), "betaflight")
    assert not bf.ok and "--lsb-per-gauss" in bf.reason
    bf = pymagcal.export(calibration(), "betaflight", lsb_per_gauss=1090)
    assert not bf.ok and "--offsets-only" in bf.reason
    bf = pymagcal.export(calibration(), "betaflight", lsb_per_gauss=1090, offsets_only=True)
    assert bf.ok and bf.warnings and bf.text.endswith("save\n")
    assert [q.value for q in bf.params] == [round(v * 10.9) for v in B]
    inav = pymagcal.export(calibration(w=np.diag([1.05, 0.97, 1.01])), "inav", lsb_per_gauss=1090)
    assert inav.ok and [q.name for q in inav.params][3:] == ["maggain_x", "maggain_y", "maggain_z"]
    assert all(q.integer for q in inav.params)


def test_bad_input_is_a_clear_error(rng):
    # 2-D where the firmware's calibration is 3-D: a refusal with the reason.
    flat = calibration(b=[3.0, -4.0], w=np.eye(2))
    for to in ("ardupilot", "px4", "px4-shell", "betaflight", "inav"):
        r = pymagcal.export(flat, to)
        assert not r.ok and "2-D calibration cannot be exported to " + to in r.reason
    # NaN: in a Calibration the exporter refuses it; in a dict or file the reader does.
    a, b = TRUTHS["axis"]
    cal = pymagcal.fit(simulate(rng, 300, a, b, FIELD, 0.05), field=FIELD, unit="uT")
    cal.hard_iron[1] = np.nan
    r = cal.export("ros2")
    assert not r.ok and "non-finite" in r.reason
    with pytest.raises(pymagcal.ExportError, match="non-finite"):
        r.raise_for_status()
    with pytest.raises(pymagcal.CalibrationFileError, match="calibration: the calibration holds non-finite"):
        pymagcal.export(calibration(b=[1.0, math.nan, 2.0]))
    # Wrong shapes.
    cal.hard_iron = np.zeros(4)
    with pytest.raises(ValueError, match="hard_iron must be"):
        cal.export()
    with pytest.raises(pymagcal.CalibrationFileError, match="'hard_iron' must be a list of 2 or 3"):
        pymagcal.export(calibration(b=[1.0, 2.0, 3.0, 4.0]))
    with pytest.raises(pymagcal.CalibrationFileError, match="row 1 must hold 3 numbers .* square"):
        pymagcal.export(calibration(w=[[1, 0, 0], [0, 1], [0, 0, 1]]))
    with pytest.raises(pymagcal.CalibrationFileError, match="singular"):
        pymagcal.export(calibration(w=np.zeros((3, 3))))
    with pytest.raises(pymagcal.CalibrationFileError, match="missing key 'correction'"):
        pymagcal.export({"hard_iron": [1.0, 2.0, 3.0]})
    with pytest.raises(pymagcal.CalibrationFileError, match="status is \"degenerate\""):
        pymagcal.export(calibration(status="degenerate"))
    # Unknown firmware, unknown unit, wrong types.
    with pytest.raises(ValueError, match="to must be one of ardupilot, px4"):
        pymagcal.export(calibration(), "apm")
    with pytest.raises(ValueError, match="unit must be one of"):
        pymagcal.export(calibration(), unit="gauss")
    with pytest.raises(TypeError, match="index must be an integer"):
        pymagcal.export(calibration(), index=1.5)
    with pytest.raises(ValueError, match="device_id is out of range"):
        pymagcal.export(calibration(), "px4", device_id=1 << 70)
    with pytest.raises(TypeError, match="calibration must be"):
        pymagcal.export(42)
    # Out-of-range options are the exporter's refusals.
    assert "--index must be 1, 2 or 3" in pymagcal.export(calibration(), index=4).reason
    assert "--device-id must be between" in pymagcal.export(calibration(), "px4", device_id=-3).reason
    assert "non-negative" in pymagcal.export(calibration(), rotation_tolerance_deg=math.nan).reason
    # A fit that returned no calibration.
    failed = pymagcal.fit(np.column_stack([np.ones(50), np.zeros(50), np.zeros(50)]))
    assert not failed.ok
    with pytest.raises(pymagcal.CalibrationError):
        failed.export()


def test_calibration_files_refused_as_magcal_export_refuses_them(tmp_path):
    p = tmp_path / "twice.json"
    p.write_text('{"hard_iron": [1, 2, 3], "hard_iron": [1, 2, 3], "correction": [[1,0,0],[0,1,0],[0,0,1]]}')
    with pytest.raises(pymagcal.CalibrationFileError, match="the key \"hard_iron\" appears twice"):
        pymagcal.export(p)
    p.write_text('{"hard_iron": [NaN, 2, 3], "correction": [[1,0,0],[0,1,0],[0,0,1]]}')
    with pytest.raises(pymagcal.CalibrationFileError, match="not a JSON object"):
        pymagcal.export(p)
    p.write_text(json.dumps(calibration(model="axis")))
    with pytest.raises(pymagcal.CalibrationFileError, match="'model' is \"axis\" but 'correction' is not diagonal"):
        pymagcal.export(p)
    with pytest.raises(OSError):
        pymagcal.export(tmp_path / "missing.json")
