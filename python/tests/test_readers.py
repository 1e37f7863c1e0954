"""The log readers on small logs written here: a ROS 2 bag and an MCAP by rosbags itself, a PX4
ULog and an ArduPilot DataFlash log byte by byte after their published formats (neither pyulog
nor pymavlink writes a log from nothing), read back through pyulog and pymavlink."""

from __future__ import annotations

import struct

import numpy as np
import pytest

import pymagcal
from pymagcal import readers
from conftest import TRUTHS, simulate


# ---- ROS 2 ---------------------------------------------------------------------------------

def write_ros2(path, mag_tesla, storage="sqlite3"):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    MagneticField = ts.types["sensor_msgs/msg/MagneticField"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection("/imu/mag", "sensor_msgs/msg/MagneticField", typestore=ts)
        for i, v in enumerate(mag_tesla):
            t_ns = 1_700_000_000_000_000_000 + i * 10_000_000
            msg = MagneticField(
                header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="imu_link"),
                magnetic_field=Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                magnetic_field_covariance=np.zeros(9, dtype=np.float64))
            w.write(conn, t_ns, ts.serialize_cdr(msg, "sensor_msgs/msg/MagneticField"))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_tesla(rng, tmp_path, storage):
    pytest.importorskip("rosbags", reason="rosbags not installed (pymagcal[ros])")
    a, b = TRUTHS["axis"]
    h_ut = simulate(rng, 600, a, b, 50.0, 0.05)
    bag = tmp_path / "bag"
    write_ros2(bag, h_ut * 1e-6, storage)
    log = readers.read(str(bag))
    assert log.unit == "T" and log.source == "/imu/mag" and log.meta["frame_id"] == "imu_link"
    np.testing.assert_allclose(log.in_unit("uT"), h_ut, rtol=1e-12)
    np.testing.assert_allclose(np.diff(log.t), 0.01, atol=1e-6)
    cal = pymagcal.fit(log.in_unit("uT"), field=50.0, model="axis")
    np.testing.assert_allclose(cal.hard_iron, b, atol=0.05)


# ---- PX4 ULog (docs.px4.io, "ULog File Format") ----------------------------------------------

def ulog_message(kind, payload):
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path, mag_gauss, t0_us=1_000_000, dt_us=20_000):
    fmt = b"sensor_mag:uint64_t timestamp;uint32_t device_id;float x;float y;float z;"
    out = b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", t0_us)
    out += ulog_message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += ulog_message("F", fmt)
    out += ulog_message("A", struct.pack("<BH", 0, 0) + b"sensor_mag")
    for i, v in enumerate(mag_gauss):
        row = struct.pack("<QI3f", t0_us + i * dt_us, 0x2A0B01, *map(float, v))
        out += ulog_message("D", struct.pack("<H", 0) + row)
    path.write_bytes(out)


def test_px4_ulog_sensor_mag_gauss(rng, tmp_path):
    pytest.importorskip("pyulog", reason="pyulog not installed (pymagcal[px4])")
    a, b = TRUTHS["full"]
    h_g = simulate(rng, 800, a, b * 0.01, 0.5, 0.0005)  # gauss: a 0.5 G field
    p = tmp_path / "flight.ulg"
    write_ulog(p, h_g)
    assert readers.detect(str(p)) == "ulog"
    log = readers.read(str(p))
    assert log.unit == "G" and log.source == "sensor_mag[0]" and log.meta["device_id"] == 0x2A0B01
    np.testing.assert_allclose(log.mag, h_g.astype(np.float32), rtol=0, atol=1e-7)
    np.testing.assert_allclose(log.t[:3], [1.0, 1.02, 1.04])
    cal = pymagcal.fit(log.mag, field=0.5, model="full")
    np.testing.assert_allclose(cal.hard_iron, b * 0.01, atol=5e-4)
    with pytest.raises(readers.ReaderError, match="no sensor_mag instance 1"):
        readers.read(str(p), instance=1)


# ---- ArduPilot DataFlash (ArduPilot's LogStructure.h: FMT, PARM, MAG) --------------------------

def df_fmt(msg_type, length, name, fmt, cols):
    payload = struct.pack("<BB4s16s64s", msg_type, length, name.encode(), fmt.encode(), cols.encode())
    return b"\xa3\x95\x80" + payload


def write_dataflash(path, logged_mg, ofs, mot, params, dt_us=10_000):
    out = df_fmt(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += df_fmt(64, 31, "PARM", "QNf", "TimeUS,Name,Value")
    out += df_fmt(65, 35, "MAG", "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S")
    for name, value in params.items():
        out += b"\xa3\x95\x40" + struct.pack("<Q16sf", 1000, name.encode(), value)
    for i, v in enumerate(logged_mg):
        out += b"\xa3\x95\x41" + struct.pack("<QB9hBI", 2000 + i * dt_us, 0, *map(int, v), *ofs, *mot, 1, 0)
    path.write_bytes(out)


def test_ardupilot_bin_undoes_the_vehicle_calibration(rng, tmp_path):
    pytest.importorskip("pymavlink", reason="pymavlink not installed (pymagcal[ardupilot])")
    # Raw readings in mGauss of a sensor with hard iron b and soft iron A, field 500 mG.
    a, b = TRUTHS["full"]
    raw = simulate(rng, 1500, a, b * 10, 500.0, 0.5)
    # The vehicle's (imperfect, older) calibration, as ArduPilot applies it:
    # m = M (s (r + o)) + c, ofs o = COMPASS_OFS_*, M from COMPASS_DIA_*/ODI_*, s = COMPASS_SCALE.
    ofs = (-40, -290, 170)
    mot = (3, -2, 1)
    dia, odi, scale = (0.95, 1.04, 0.98), (0.02, -0.01, 0.03), 1.01
    m = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    logged = np.round((scale * (raw + ofs)) @ m.T + mot)
    params = {f"COMPASS_DIA_{ax}": v for ax, v in zip("XYZ", dia)}
    params.update({f"COMPASS_ODI_{ax}": v for ax, v in zip("XYZ", odi)})
    params["COMPASS_SCALE"] = scale
    params["COMPASS_OFS_X"] = float(ofs[0])  # also logged per message as OfsX..Z
    p = tmp_path / "00000001.BIN"
    write_dataflash(p, logged, ofs, mot, params)
    assert readers.detect(str(p)) == "dataflash"
    log = readers.read(str(p))
    assert log.unit == "mG" and log.meta["calibration_undone"]
    np.testing.assert_array_equal(log.meta["logged_calibrated"], logged)
    # Raw again, up to the int16 rounding of the logged values (0.5 mG through M^-1 / s).
    np.testing.assert_allclose(log.mag, raw, atol=1.0)
    np.testing.assert_allclose(log.t[:2], [0.002, 0.012], atol=1e-9)  # TimeUS, seconds
    cal = pymagcal.fit(log.mag, field=500.0, model="full")
    np.testing.assert_allclose(cal.hard_iron, b * 10, atol=1.0)
    np.testing.assert_allclose(cal.correction, np.linalg.inv(a), atol=3e-3)


def test_ardupilot_scale_outside_its_range_is_not_applied(rng, tmp_path):
    pytest.importorskip("pymavlink", reason="pymavlink not installed (pymagcal[ardupilot])")
    # Compass::have_scale_factor(): a COMPASS_SCALE outside [1/1.5, 1.5] is not applied by the
    # vehicle, so the logged field carries no scale and the reader must not divide by it.
    a, b = TRUTHS["axis"]
    raw = simulate(rng, 400, a, b * 10, 500.0, 0.5)
    ofs, mot = (12, -30, 8), (0, 0, 0)
    logged = np.round(raw + ofs)
    p = tmp_path / "00000002.BIN"
    write_dataflash(p, logged, ofs, mot, {"COMPASS_SCALE": 2.0})
    log = readers.read(str(p))
    np.testing.assert_allclose(log.mag, raw, atol=0.51)


def test_cli_reads_a_log(rng, tmp_path):
    pytest.importorskip("pyulog", reason="pyulog not installed (pymagcal[px4])")
    import json
    import subprocess
    import sys
    a, b = TRUTHS["axis"]
    p = tmp_path / "f.ulg"
    write_ulog(p, simulate(rng, 600, a, b * 0.01, 0.5, 0.0005))
    out = subprocess.run([sys.executable, "-m", "pymagcal", "fit", "--unit", "mG", "--field", "500",
                          "--model", "axis", str(p)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    j = json.loads(out.stdout)
    assert j["unit"] == "mG" and j["log"]["format"] == "ulog" and j["log"]["unit"] == "G"
    np.testing.assert_allclose(j["hard_iron"], b * 10, atol=0.5)


def test_missing_file_and_unknown_unit(tmp_path):
    with pytest.raises(readers.ReaderError, match="cannot open"):
        readers.detect(str(tmp_path / "none.bin"))
    with pytest.raises(readers.ReaderError, match="unknown unit"):
        readers.unit_factor("Oe", "T")
    assert readers.unit_factor("G", "uT") == pytest.approx(100.0)


def test_csv_columns_found_by_their_common_names(rng, tmp_path):
    # The rules of magcal fit without --columns (apps/csv.hpp): the same names, the same unit.
    assert readers.find_field_columns(["t", "MagX", "MagY", "MagZ"]) == (["MagX", "MagY", "MagZ"], "")
    assert readers.find_field_columns(["t_s", "mx_uT", "my_uT", "mz_uT", "ax_mps2"]) == (
        ["mx_uT", "my_uT", "mz_uT"], "uT")
    assert readers.find_field_columns(["Mag X [mG]", "Mag Y [mG]", "Mag Z [mG]"]) == (
        ["Mag X [mG]", "Mag Y [mG]", "Mag Z [mG]"], "mG")
    assert readers.find_field_columns(["mag_x", "mag_y"], dim=2) == (["mag_x", "mag_y"], "")
    with pytest.raises(readers.ReaderError, match="3 columns: mx, my, bz"):
        readers.find_field_columns(["mx", "my", "bz"])
    with pytest.raises(readers.ReaderError, match="no magnetometer columns"):
        readers.find_field_columns(["mx_uT", "my_nT", "mz_uT"])  # units differ between axes
    a, b = TRUTHS["axis"]
    h = simulate(rng, 300, a, b, 50.0, 0.05)
    p = tmp_path / "named.csv"
    p.write_text("t_s,mx_uT,my_uT,mz_uT\n" + "".join(
        f"{0.01 * k},{x},{y},{z}\n" for k, (x, y, z) in enumerate(h)))
    log = readers.read_csv(str(p))
    assert log.unit == "uT" and log.meta["columns"] == ["mx_uT", "my_uT", "mz_uT"]
    np.testing.assert_allclose(log.mag, h)
