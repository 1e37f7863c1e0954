"""The log readers on small logs written here: ROS 2 bags, an MCAP and a ROS 1 bag by rosbags
itself, PX4 ULogs and ArduPilot DataFlash logs (binary and text) byte by byte after their
published formats (neither pyulog nor pymavlink writes a log from nothing). The ULog and
DataFlash logs are read by the module's native readers and compared with what pyulog and
pymavlink decode from the same bytes."""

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
    with pytest.raises(readers.ReaderError, match=r"no magnetometer instance 1 in this ULog \(instances: 0 "
                                                  r"\(sensor_mag\[0\], 800 readings\)"):
        readers.read(str(p), instance=1)
    # The same bytes as pyulog decodes them.
    pyulog = pytest.importorskip("pyulog", reason="pyulog not installed")
    d = pyulog.ULog(str(p), ["sensor_mag"]).data_list[0].data
    np.testing.assert_array_equal(log.mag, np.column_stack([d["x"], d["y"], d["z"]]))
    np.testing.assert_array_equal(log.t, d["timestamp"] * 1e-6)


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
    assert log.unit == "mG" and log.meta["calibration_undone"] == 1500
    np.testing.assert_allclose(log.mag, pymavlink_undone(p), rtol=1e-12, atol=1e-9)  # LU vs inv
    # Raw again, up to the int16 rounding of the logged values (0.5 mG through M^-1 / s).
    np.testing.assert_allclose(log.mag, raw, atol=1.0)
    np.testing.assert_allclose(log.t[:2], [0.002, 0.012], atol=1e-9)  # TimeUS, seconds
    cal = pymagcal.fit(log.mag, field=500.0, model="full")
    np.testing.assert_allclose(cal.hard_iron, b * 10, atol=1.0)
    np.testing.assert_allclose(cal.correction, np.linalg.inv(a), atol=3e-3)


def test_ardupilot_scale_outside_its_range_is_not_applied(rng, tmp_path):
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
    assert j["unit"] == "mG" and j["log"]["format"] == "ULog" and j["log"]["unit"] == "G"
    assert j["log"]["converted_to"] == "mG" and j["log"]["truncated"] is False
    np.testing.assert_allclose(j["hard_iron"], b * 10, atol=0.5)


def pymavlink_undone(path, instance=0):
    """The raw readings of a DataFlash log's MAG messages by pymavlink's decoder and
    AP_Compass_Backend::correct_field() inverted here, as an independent reference for the
    native reader (the formula of the readers module comment)."""
    DFReader = pytest.importorskip("pymavlink.DFReader", reason="pymavlink not installed")
    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    params, out = {}, []
    suffix = "" if instance == 0 else str(instance + 1)
    while (m := log.recv_match(type=["MAG", "PARM"])) is not None:
        if m.get_type() == "PARM":
            params[m.Name] = float(m.Value)
            continue
        if getattr(m, "I", 0) != instance:
            continue
        dia = np.array([params.get(f"COMPASS_DIA{suffix}_{a}", 0.0) for a in "XYZ"])
        odi = np.array([params.get(f"COMPASS_ODI{suffix}_{a}", 0.0) for a in "XYZ"])
        scale = params.get(f"COMPASS_SCALE{suffix}", 0.0)
        if not np.any(dia):
            dia = np.ones(3)
        mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
        s = scale if 1 / 1.5 <= scale <= 1.5 else 1.0
        field = np.array([m.MagX, m.MagY, m.MagZ], dtype=np.float64)
        ofs = np.array([m.OfsX, m.OfsY, m.OfsZ], dtype=np.float64)
        mot = np.array([m.MOX, m.MOY, m.MOZ], dtype=np.float64)
        out.append(np.linalg.inv(mat) @ (field - mot) / s - ofs)
    return np.asarray(out)


def ulog_bytes(formats, subscriptions, rows, t0_us=1_000_000):
    """A ULog: the header, the flag bits, the formats ('F'), the subscriptions ('A': msg_id ->
    (multi_id, topic)) and the data ('D': (msg_id, payload) in file order)."""
    out = b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", t0_us)
    out += ulog_message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    for f in formats:
        out += ulog_message("F", f)
    for msg_id, (multi_id, topic) in subscriptions.items():
        out += ulog_message("A", struct.pack("<BH", multi_id, msg_id) + topic)
    for msg_id, payload in rows:
        out += ulog_message("D", struct.pack("<H", msg_id) + payload)
    return out


SENSOR_MAG = b"sensor_mag:uint64_t timestamp;uint32_t device_id;float x;float y;float z;"
SENSOR_COMBINED = (b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
                   b"int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
                   b"uint32_t accelerometer_integral_dt;")


def test_ulog_two_magnetometers_and_the_imu(rng, tmp_path):
    # Two sensor_mag instances (as PX4 logs an external and an internal compass) and
    # sensor_combined at twice their rate: each instance by --instance, the IMU beside them.
    h0 = rng.normal(size=(200, 3)).astype(np.float32) * 0.3
    h1 = rng.normal(size=(200, 3)).astype(np.float32) * 0.3
    acc = rng.normal(size=(400, 3)).astype(np.float32)
    gyr = rng.normal(size=(400, 3)).astype(np.float32) * 0.1
    rows = []
    for k in range(400):
        t = 1_000_000 + 5_000 * k
        rows.append((2, struct.pack("<Q3fIi3fI", t, *gyr[k], 5000, 0, *acc[k], 5000)))
        if k % 2 == 0:
            rows.append((0, struct.pack("<QI3f", t, 0x11, *h0[k // 2])))
            rows.append((1, struct.pack("<QI3f", t + 100, 0x22, *h1[k // 2])))
    q = rng.normal(size=(10, 4)).astype(np.float32)
    rows += [(3, struct.pack("<Q4f", 1_000_000 + 100_000 * k, *q[k])) for k in range(10)]
    p = tmp_path / "two.ulg"
    p.write_bytes(ulog_bytes([SENSOR_MAG, SENSOR_COMBINED, b"vehicle_attitude:uint64_t timestamp;float[4] q;"],
                             {0: (0, b"sensor_mag"), 1: (1, b"sensor_mag"), 2: (0, b"sensor_combined"),
                              3: (0, b"vehicle_attitude")}, rows))
    log0, log1 = readers.read(str(p)), readers.read(str(p), instance=1)
    np.testing.assert_array_equal(log0.mag, h0)
    np.testing.assert_array_equal(log1.mag, h1)
    assert (log0.meta["device_id"], log1.meta["device_id"]) == (0x11, 0x22)
    assert [i["instance"] for i in log0.meta["instances"]] == [0, 1]
    np.testing.assert_array_equal(log0.accel, acc)
    np.testing.assert_array_equal(log0.gyro, gyr)
    assert log0.accel_unit == "m/s^2" and log0.gyro_unit == "rad/s" and len(log0.accel_t) == 400
    assert log0.meta["attitude_form"] == "quaternion_wxyz"
    np.testing.assert_array_equal(log0.meta["attitude"], q)
    np.testing.assert_allclose(log0.meta["attitude_t"], 1.0 + 0.1 * np.arange(10))
    assert log0.meta["gps"].shape == (0, 6)
    pyulog = pytest.importorskip("pyulog", reason="pyulog not installed")
    u = pyulog.ULog(str(p))
    by = {(d.name, d.multi_id): d.data for d in u.data_list}
    np.testing.assert_array_equal(log1.t, by[("sensor_mag", 1)]["timestamp"] * 1e-6)
    c = by[("sensor_combined", 0)]
    np.testing.assert_array_equal(log0.accel, np.column_stack([c[f"accelerometer_m_s2[{i}]"] for i in range(3)]))
    np.testing.assert_array_equal(log0.accel_t, c["timestamp"] * 1e-6)


def test_ulog_before_sensor_mag_reads_sensor_combined(rng, tmp_path):
    # PX4 before about 2019 logged the magnetometer in sensor_combined only, repeating the last
    # reading until a new one arrived; each new one is read once, at its own time.
    fmt = (b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
           b"int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
           b"uint32_t accelerometer_integral_dt;int32_t magnetometer_timestamp_relative;"
           b"float[3] magnetometer_ga;")
    h = rng.normal(size=(50, 3)).astype(np.float32) * 0.3
    rows = []
    for k in range(100):
        t = 2_000_000 + 4_000 * k
        rel = -(4_000 * (k % 2))  # the reading of the step before, logged again
        rows.append((0, struct.pack("<Q3fIi3fIi3f", t, 0, 0, 0, 4000, 0, 0, 0, 9.8, 4000, rel, *h[k // 2])))
    p = tmp_path / "old.ulg"
    p.write_bytes(ulog_bytes([fmt], {0: (0, b"sensor_combined")}, rows))
    log = readers.read(str(p))
    assert log.source == "sensor_combined.magnetometer_ga" and log.unit == "G"
    np.testing.assert_array_equal(log.mag, h)
    np.testing.assert_allclose(log.t, 2.0 + 0.008 * np.arange(50))
    assert len(log.accel_t) == 100


def test_truncated_and_damaged_logs_say_so(rng, tmp_path):
    h = rng.normal(size=(100, 3)) * 0.3
    p = tmp_path / "whole.ulg"
    write_ulog(p, h)
    whole = p.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(whole[:-10])  # inside the last message
    with pytest.warns(readers.LogWarning, match="truncated file"):
        log = readers.read(str(cut))
    assert log.meta["truncated"] and len(log.mag) == 99
    # A run of garbage inside the log: skipped and counted, the reader finds the next message
    # at a sync marker.
    sync = ulog_message("S", bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12]))
    at = len(whole) // 2
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(whole[:at] + b"\xff" * 37 + sync + whole[at:])
    with pytest.warns(readers.LogWarning, match="damaged message"):
        log = readers.read(str(bad))
    assert log.meta["damaged"] >= 1 and log.meta["damaged_bytes"] >= 37 and not log.meta["truncated"]


def df_text(logged_by_instance, names=("MAG", "MAG2")):
    """A text DataFlash log as Mission Planner writes it: FMT lines, then one line per message."""
    lines = ["FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns"]
    for k, name in enumerate(names):
        lines.append(f"FMT, {65 + k}, 29, {name}, Qhhhhhhhhh, TimeUS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ")
    for i, v in enumerate(zip(*logged_by_instance)):
        for name, row in zip(names, v):
            lines.append(f"{name}, {2000 + 10000 * i}, " + ", ".join(str(int(x)) for x in row) + ", 0, 0, 0, 0, 0, 0")
    return "\n".join(lines) + "\n"


def test_older_dataflash_mag2_binary_and_text(rng, tmp_path):
    # Firmware before the instance field logged one message per compass: MAG, MAG2, MAG3.
    m0 = np.round(rng.normal(size=(120, 3)) * 300)
    m1 = np.round(rng.normal(size=(120, 3)) * 300)
    out = df_fmt(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    cols = "TimeUS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ"
    out += df_fmt(65, 29, "MAG", "Qhhhhhhhhh", cols) + df_fmt(66, 29, "MAG2", "Qhhhhhhhhh", cols)
    for i in range(120):
        t = 2000 + 10000 * i
        out += b"\xa3\x95\x41" + struct.pack("<Q9h", t, *map(int, m0[i]), 0, 0, 0, 0, 0, 0)
        out += b"\xa3\x95\x42" + struct.pack("<Q9h", t, *map(int, m1[i]), 0, 0, 0, 0, 0, 0)
    b = tmp_path / "old.bin"
    b.write_bytes(out)
    t = tmp_path / "old.log"
    t.write_text(df_text([m0, m1]))
    assert readers.detect(str(t)) == "dataflash_text"
    for path in (b, t):
        log = readers.read(str(path), instance=1)
        assert log.source == "MAG2" and log.unit == "mG"
        np.testing.assert_array_equal(log.mag, m1)
        np.testing.assert_array_equal(readers.read(str(path)).mag, m0)
    with pytest.raises(readers.ReaderError, match="no magnetometer instance 2 .*read from MAG, MAG2, MAG3"):
        readers.read(str(t), instance=2)


def test_dataflash_imu_and_standard_input(rng, tmp_path, monkeypatch):
    import io
    out = df_fmt(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += df_fmt(65, 35, "MAG", "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S")
    out += df_fmt(70, 36, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    mag = np.round(rng.normal(size=(60, 3)) * 300)
    acc = rng.normal(size=(120, 3)).astype(np.float32)
    for k in range(120):
        out += b"\xa3\x95\x46" + struct.pack("<QB6f", 1000 * k, 0, 0.1, 0.2, 0.3, *acc[k])
        out += b"\xa3\x95\x46" + struct.pack("<QB6f", 1000 * k, 1, 9, 9, 9, 9, 9, 9)  # the second IMU
        if k % 2 == 0:
            out += b"\xa3\x95\x41" + struct.pack("<QB9hBI", 1000 * k, 0, *map(int, mag[k // 2]), 0, 0, 0, 0, 0, 0, 1, 0)
    monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(out)))
    log = readers.read("-")
    np.testing.assert_array_equal(log.mag, mag)
    np.testing.assert_array_equal(log.accel, acc)
    np.testing.assert_allclose(log.gyro, np.tile(np.float32([0.1, 0.2, 0.3]), (120, 1)))
    assert log.meta["imu_source"] == "IMU[0]" and log.meta["format"] == "DataFlash"


def test_unknown_and_empty_files_are_named_as_such(tmp_path):
    junk = tmp_path / "x.dat"
    junk.write_bytes(b"\x00\x01\x02 binary")
    with pytest.raises(readers.ReaderError, match="not a log pymagcal reads"):
        readers.read(str(junk))
    empty = tmp_path / "e.ulg"
    empty.write_bytes(b"")
    with pytest.raises(readers.ReaderError, match="the file is empty"):
        readers.read(str(empty))
    text = tmp_path / "t.bin"
    text.write_text("t,mx,my,mz\n")
    assert readers.detect(str(text)) == "unknown"


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_vectorised_decoding_equals_rosbags(rng, tmp_path, storage):
    # The readers fetch the messages themselves (sqlite3, MCAP) and decode MagneticField and Imu
    # CDR bytes with numpy; rosbags' own reading and deserialisation must give the same numbers
    # in the same order, whatever the frame_id's length (the alignment moves with it).
    pytest.importorskip("rosbags", reason="rosbags not installed (pymagcal[ros])")
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time, Vector3 = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"]
    h = rng.normal(size=(60, 3)) * 5e-5
    imu = rng.normal(size=(60, 10))
    bag = tmp_path / "bag"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(bag, version=9, storage_plugin=plugin) as w:
        cm = w.add_connection("/mag", "sensor_msgs/msg/MagneticField", typestore=ts)
        ci = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        for i in range(60):
            stamp = Time(sec=1000 + i, nanosec=123456789 * (i % 7))
            frame = ["a", "imu_link", "a_much_longer_frame_name"][i % 3]
            m = T["sensor_msgs/msg/MagneticField"](
                header=Header(stamp=stamp, frame_id=frame), magnetic_field=Vector3(*map(float, h[i])),
                magnetic_field_covariance=np.zeros(9))
            w.write(cm, i, ts.serialize_cdr(m, "sensor_msgs/msg/MagneticField"))
            q = T["geometry_msgs/msg/Quaternion"](*map(float, imu[i, :4]))
            u = T["sensor_msgs/msg/Imu"](
                header=Header(stamp=stamp, frame_id=frame), orientation=q, orientation_covariance=np.ones(9),
                angular_velocity=Vector3(*map(float, imu[i, 4:7])), angular_velocity_covariance=np.ones(9) * 2,
                linear_acceleration=Vector3(*map(float, imu[i, 7:10])), linear_acceleration_covariance=np.ones(9) * 3)
            w.write(ci, i, ts.serialize_cdr(u, "sensor_msgs/msg/Imu"))
    def not_used(*args, **kwargs):
        raise AssertionError("the bag was read through rosbags' message iteration")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(AnyReader, "messages", not_used)  # the readers' own path is the one tested
        log = readers.read(str(bag))
    with AnyReader([bag]) as r:
        ref = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/mag"]
        ref_imu = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/imu"]
    np.testing.assert_array_equal(log.mag, [[m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z] for m in ref])
    np.testing.assert_array_equal(log.t, [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in ref])
    np.testing.assert_array_equal(log.gyro, [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                                             for m in ref_imu])
    np.testing.assert_array_equal(log.accel, [[m.linear_acceleration.x, m.linear_acceleration.y,
                                               m.linear_acceleration.z] for m in ref_imu])
    assert log.meta["frame_id"] == "a"


def test_ros1_bag_and_ros2_bag_without_definitions(rng, tmp_path):
    pytest.importorskip("rosbags", reason="rosbags not installed (pymagcal[ros])")
    import shutil
    import sqlite3
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.typesys import Stores, get_typestore
    h = rng.normal(size=(40, 3)) * 5e-5
    ts = get_typestore(Stores.ROS1_NOETIC)
    MF, Header = ts.types["sensor_msgs/msg/MagneticField"], ts.types["std_msgs/msg/Header"]
    Time, Vector3 = ts.types["builtin_interfaces/msg/Time"], ts.types["geometry_msgs/msg/Vector3"]
    bag = tmp_path / "imu.bag"
    with Writer1(bag) as w:
        conn = w.add_connection("/mag", "sensor_msgs/msg/MagneticField", typestore=ts)
        for i, v in enumerate(h):
            msg = MF(header=Header(seq=i, stamp=Time(sec=100 + i, nanosec=0), frame_id="imu"),
                     magnetic_field=Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                     magnetic_field_covariance=np.zeros(9))
            w.write(conn, (100 + i) * 10**9, ts.serialize_ros1(msg, "sensor_msgs/msg/MagneticField"))
    assert readers.detect(str(bag)) == "ros1"
    for path in (bag, shutil.copy(bag, tmp_path / "renamed.dat")):
        log = readers.read(str(path))
        np.testing.assert_array_equal(log.mag, h)
        np.testing.assert_array_equal(log.t, 100.0 + np.arange(40))
    # A sqlite3 bag as ROS 2 wrote them before Iron: no message definitions in the database.
    d = tmp_path / "humble"
    write_ros2(d, h)
    con = sqlite3.connect(next(d.glob("*.db3")))
    con.execute("delete from message_definitions")
    con.commit()
    con.close()
    np.testing.assert_array_equal(readers.read(str(d)).mag, h)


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
