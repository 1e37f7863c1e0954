"""Magnetometer samples from logs, with time stamps and units made explicit.

Each reader returns a ``LogSamples``: ``mag`` (N, 3) float64 in ``unit``, ``t`` (N,) seconds,
and, where the log has them, ``accel`` / ``gyro`` with their own times and units. The parsing is
done by each format's maintained library, installed as an optional extra:

- PX4 ULog (``pymagcal[px4]``, pyulog): topic ``sensor_mag``, the driver's reading in gauss,
  in the board (FRD) frame, before PX4's calibration; ``vehicle_magnetometer`` is already
  calibrated and is not what a calibration should be fitted to. Accelerometer and gyro from
  ``sensor_combined`` (m/s^2, rad/s) when logged.
- ArduPilot DataFlash ``.bin`` (``pymavlink[ardupilot]``, DFReader): ``MAG`` messages carry the
  field *after* the vehicle's calibration, in milligauss. ArduPilot (checked against
  libraries/AP_Compass/AP_Compass_Backend.cpp, accumulate_sample() and correct_field(), and
  AP_Compass_Logging.cpp, ArduPilot master of 2025) first rotates the sensor's reading into the
  body frame (board orientation, the driver's rotation, COMPASS_ORIENT*), then corrects it:
  m = M (s (r + o)) + c,  with o the offsets added (COMPASS_OFS*, logged per message as
  OfsX..Z, as int16), s the scale (COMPASS_SCALE*, applied only inside [1/1.5, 1.5], else 1:
  Compass::have_scale_factor), M the symmetric matrix [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y,
  ODI_Z], [ODI_Y, ODI_Z, DIA_Z]] of COMPASS_DIA*/ODI* (an all-zero diagonal meaning identity),
  c the motor compensation added last (logged as MOX..Z). The reader undoes it:
  r = M^-1 (m - c) / s - o, with the parameters in force at each message (PARM messages).
  r is the raw field in the *body* frame (the rotation is not undone: a fixed rotation leaves the
  fit's locus an ellipsoid, and the body frame is where ArduPilot's own offsets live). Exact up
  to the log's int16 truncation; firmware older than the scale factor (about 2019) added the
  motor term before the matrix, which the reader does not model.
- ROS 2 bags and MCAP (``pymagcal[ros]``, rosbags): ``sensor_msgs/msg/MagneticField`` in tesla
  (REP 145 / the message definition), time from the message header; IMU from
  ``sensor_msgs/msg/Imu`` (m/s^2, rad/s).
- CSV: the C++ CLI's rules (a header line, named columns, rows with NaN/Inf skipped).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

_TESLA = {"T": 1.0, "mT": 1e-3, "uT": 1e-6, "nT": 1e-9, "G": 1e-4, "mG": 1e-7}


class ReaderError(ValueError):
    """A log that cannot be read (missing extra, no magnetometer, malformed file)."""


def unit_factor(from_unit: str, to_unit: str) -> float:
    """Multiplier taking values in ``from_unit`` to ``to_unit`` (T, mT, uT, nT, G, mG)."""
    try:
        return _TESLA[from_unit] / _TESLA[to_unit]
    except KeyError as e:
        raise ReaderError(f"unknown unit {e.args[0]!r}; known: {sorted(_TESLA)}") from None


@dataclasses.dataclass
class LogSamples:
    mag: np.ndarray                      #: (N, 3) float64, sensor frame, in ``unit``
    t: np.ndarray                        #: (N,) seconds (the log's clock)
    unit: str                            #: unit of ``mag`` ("G", "mG", "T", ...)
    source: str                          #: which message/topic the samples came from
    accel: Optional[np.ndarray] = None   #: (M, 3) specific force, ``accel_unit``
    accel_t: Optional[np.ndarray] = None
    accel_unit: Optional[str] = None
    gyro: Optional[np.ndarray] = None    #: (M, 3) angular rate, ``gyro_unit``
    gyro_t: Optional[np.ndarray] = None
    gyro_unit: Optional[str] = None
    meta: Dict[str, Any] = dataclasses.field(default_factory=dict)

    def in_unit(self, unit: str) -> np.ndarray:
        """``mag`` converted to ``unit`` (a new array)."""
        return self.mag * unit_factor(self.unit, unit)


def detect(path: str) -> str:
    """'csv', 'ulog', 'dataflash' or 'ros2' from the file's name and first bytes."""
    if os.path.isdir(path):
        return "ros2"
    low = path.lower()
    if low.endswith((".mcap", ".db3")):
        return "ros2"
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as e:
        raise ReaderError(f"cannot open '{path}'") from e
    if head.startswith(b"ULog\x01\x12\x35"):
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash"
    if head.startswith(b"\x89MCAP"):
        return "ros2"
    return "csv"


def read(path: str, instance: int = 0) -> LogSamples:
    """Reads any supported log (not CSV: see read_csv) by its detected format."""
    kind = detect(path)
    if kind == "ulog":
        return read_ulog(path, instance)
    if kind == "dataflash":
        return read_dataflash(path, instance)
    if kind == "ros2":
        return read_ros2(path, instance=instance)
    raise ReaderError(f"'{path}' is not a ULog, DataFlash or ROS 2 log (CSV: use read_csv)")


# ---- CSV ---------------------------------------------------------------------------------------

_NAME_UNITS = {"ut": "uT", "nt": "nT", "mg": "mG", "g": "G", "t": "T", "gauss": "G",
               "mgauss": "mG", "milligauss": "mG", "tesla": "T", "microtesla": "uT",
               "nanotesla": "nT"}
_NAME_FAMILIES = ("m%", "mag%", "mag_%", "mag.%", "m_%", "magnetometer_%", "magnetometer.%",
                  "magnetic_field_%", "magnetic_field.%", "field_%", "field.%", "%")


def _split_unit(name: str) -> Tuple[str, str]:
    """(stem, unit) of a lower-cased column name, as apps/csv.cpp's split_unit."""
    body = name
    if body.endswith("]") or body.endswith(")"):
        at = body.rfind("[" if body.endswith("]") else "(")
        if at >= 0 and body[at + 1:-1] in _NAME_UNITS:
            return body[:at].rstrip(" _"), _NAME_UNITS[body[at + 1:-1]]
        return body, ""
    sep = max(body.rfind("_"), body.rfind(" "), body.rfind("-"))
    if sep > 0 and body[sep + 1:] in _NAME_UNITS:
        return body[:sep], _NAME_UNITS[body[sep + 1:]]
    return body, ""


def find_field_columns(header: Sequence[str], dim: int = 3) -> Tuple[List[str], str]:
    """The ``dim`` magnetometer columns of a CSV header found by their common names, as
    ``magcal fit`` finds them without --columns (apps/csv.hpp): per axis a of x, y, z, case
    ignored and a space read as '_', m<a>, mag<a>, mag_<a>, mag.<a>, m_<a>, magnetometer_<a>,
    magnetometer.<a>, magnetic_field_<a>, magnetic_field.<a>, field_<a>, field.<a>, then plain
    x, y, z; each with an optional unit suffix (_uT, _nT, _mG, _G, _T, [uT], (uT)) the same on
    every axis. Returns (names, unit or ""); raises ReaderError listing the header otherwise."""
    split = [_split_unit(h.lower()) for h in header]
    stems = [st.replace(" ", "_") for st, _ in split]
    for family in _NAME_FAMILIES:
        found: List[str] = []
        unit = ""
        for a in "xyz"[:dim]:
            want = family.replace("%", a)
            hits = [i for i, st in enumerate(stems) if st == want]
            if len(hits) != 1 or (found and split[hits[0]][1] != unit):
                break
            if not found:
                unit = split[hits[0]][1]
            found.append(header[hits[0]])
        if len(found) == dim:
            return found, unit
    listed = ", ".join(header[:40]) + (", ..." if len(header) > 40 else "")
    raise ReaderError(f"no magnetometer columns found by name (mx, mag_x, MagX, mx_uT, ...) among "
                      f"the header's {len(header)} columns: {listed}; name them with --columns")


def read_csv(path: str, columns: Optional[Sequence[str]] = None, unit: str = "nT",
             window: Optional[Tuple[float, float]] = None, strict: bool = False,
             dim: int = 3) -> LogSamples:
    """A CSV of readings by the C++ CLI's rules (apps/csv.cpp): a header line of unique names,
    comma-separated cells, blank lines ignored; rows with a non-finite field cell skipped (or,
    ``strict``, refused); ``window`` keeps rows whose ``t`` (or ``t_s``) lies in [t0, t1].
    ``columns`` None: the ``dim`` field columns found by name (find_field_columns()); the unit
    their names carry, if any, is the result's ``unit`` (else ``unit``) and
    ``meta["named_unit"]``; ``meta["columns"]`` names the columns read."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise ReaderError(f"cannot open '{path}'") from e
    text = raw.decode("utf-8", errors="replace")
    header: Optional[List[str]] = None
    rows: List[List[str]] = []
    lines: List[int] = []
    for no, line in enumerate(text.split("\n"), start=1):
        if line.strip(" \t\r") == "":
            continue
        cells = [c.strip(" \t").rstrip("\r").strip(" \t") for c in line.split(",")]
        if header is None:
            if cells and cells[0].startswith("\ufeff"):
                cells[0] = cells[0][1:]
            if any(c == "" for c in cells):
                raise ReaderError(f"{path}:{no}: empty column name in the header")
            if len(set(cells)) != len(cells):
                dup = next(c for c in cells if cells.count(c) > 1)
                raise ReaderError(f"{path}:{no}: duplicate column name '{dup}' in the header")
            header = cells
            continue
        if len(cells) != len(header):
            raise ReaderError(f"{path}:{no}: row has {len(cells)} cells, the header has {len(header)}")
        rows.append(cells)
        lines.append(no)
    if header is None:
        raise ReaderError(f"{path}: the file is empty: a header line of column names is needed")
    named_unit = ""
    if columns is None:
        try:
            columns, named_unit = find_field_columns(header, dim)
        except ReaderError as e:
            raise ReaderError(f"{path}: {e}") from None
        unit = named_unit or unit
    idx = []
    for name in columns:
        if name not in header:
            raise ReaderError(f"{path}: no column named '{name}' in the header")
        idx.append(header.index(name))
    tcol = None
    if "t" in header:
        tcol = header.index("t")
    elif "t_s" in header:
        tcol = header.index("t_s")
    if window is not None and tcol is None:
        raise ReaderError(f"{path}: --window needs a time column named 't' or 't_s'")

    def number(cell: str, where: str, what: str) -> float:
        try:
            return float(cell)
        except ValueError:
            raise ReaderError(f"{where}: {what}") from None

    mag, ts = [], []
    skipped, first_skipped, in_window = 0, 0, 0
    for cells, no in zip(rows, lines):
        where = f"{path}:{no}"
        t = math.nan
        if tcol is not None:
            try:
                t = float(cells[tcol])
            except ValueError:
                t = math.nan
        if window is not None:
            if not math.isfinite(t):
                raise ReaderError(f"{where}: time cell '{cells[tcol]}' is not a finite number")
            if t < window[0] or t > window[1]:
                continue
        in_window += 1
        v = [number(cells[i], where, f"cell '{cells[i][:40]}' in column '{name}' is not a number")
             for i, name in zip(idx, columns)]
        if not all(math.isfinite(x) for x in v):
            if strict:
                raise ReaderError(f"{where}: non-finite value in the field columns (--strict)")
            if skipped == 0:
                first_skipped = no
            skipped += 1
            continue
        mag.append(v)
        ts.append(t)
    m = np.asarray(mag, dtype=np.float64).reshape(-1, len(columns))
    return LogSamples(mag=m, t=np.asarray(ts, dtype=np.float64), unit=unit, source=path,
                      meta={"rows": len(rows), "skipped_rows": skipped,
                            "first_skipped_line": first_skipped, "in_window": in_window,
                            "columns": list(columns), "named_unit": named_unit,
                            "time_column": header[tcol] if tcol is not None else None})


# ---- PX4 ULog ----------------------------------------------------------------------------------

def read_ulog(path: str, instance: int = 0) -> LogSamples:
    """``sensor_mag`` (multi-instance ``instance``) of a PX4 ULog: gauss, board frame, raw."""
    try:
        from pyulog import ULog
    except ImportError as e:
        raise ReaderError("reading PX4 ULog needs pyulog: pip install 'pymagcal[px4]'") from e
    try:
        log = ULog(path, ["sensor_mag", "sensor_combined"])
    except Exception as e:  # pyulog raises its own and struct errors on a malformed file
        raise ReaderError(f"{path}: not a readable ULog ({e})") from e
    mags = [d for d in log.data_list if d.name == "sensor_mag" and d.multi_id == instance]
    if not mags:
        have = sorted({(d.name, d.multi_id) for d in log.data_list})
        raise ReaderError(f"{path}: no sensor_mag instance {instance} (topics: {have})")
    d = mags[0].data
    mag = np.column_stack([d["x"], d["y"], d["z"]]).astype(np.float64)
    out = LogSamples(mag=mag, t=np.asarray(d["timestamp"], dtype=np.float64) * 1e-6, unit="G",
                     source=f"sensor_mag[{instance}]",
                     meta={"device_id": int(d["device_id"][0]) if "device_id" in d else None})
    comb = [x for x in log.data_list if x.name == "sensor_combined"]
    if comb:
        c = comb[0].data
        t = np.asarray(c["timestamp"], dtype=np.float64) * 1e-6
        out.accel = np.column_stack([c[f"accelerometer_m_s2[{i}]"] for i in range(3)]).astype(np.float64)
        out.accel_t, out.accel_unit = t, "m/s^2"
        out.gyro = np.column_stack([c[f"gyro_rad[{i}]"] for i in range(3)]).astype(np.float64)
        out.gyro_t, out.gyro_unit = t, "rad/s"
    return out


# ---- ArduPilot DataFlash -----------------------------------------------------------------------

# Compass::have_scale_factor(): COMPASS_SCALE applies only within COMPASS_MIN_SCALE_FACTOR ..
# COMPASS_MAX_SCALE_FACTOR (AP_Compass.h: 1/1.5 .. 1.5); 0, the default, means no scaling.
_AP_MAX_SCALE = 1.5
_AP_MIN_SCALE = 1.0 / _AP_MAX_SCALE


def _param_name(base: str, instance: int, axis: str = "") -> str:
    suffix = "" if instance == 0 else str(instance + 1)
    return f"COMPASS_{base}{suffix}" + (f"_{axis}" if axis else "")


def read_dataflash(path: str, instance: int = 0) -> LogSamples:
    """``MAG`` (instance ``I``) of an ArduPilot DataFlash log, with the vehicle's calibration
    undone (see the module comment): raw readings in milligauss, body frame."""
    try:
        from pymavlink import DFReader
    except ImportError as e:
        raise ReaderError("reading ArduPilot logs needs pymavlink: pip install 'pymagcal[ardupilot]'") from e
    try:
        log = DFReader.DFReader_binary(path, zero_time_base=True)
    except Exception as e:
        raise ReaderError(f"{path}: not a readable DataFlash log ({e})") from e
    params: Dict[str, float] = {}
    mags, ts, raw_logged = [], [], []
    acc, acc_t = [], []
    undone = 0
    while True:
        m = log.recv_match(type=["MAG", "PARM", "IMU"])
        if m is None:
            break
        kind = m.get_type()
        if kind == "PARM":
            params[m.Name] = float(m.Value)
            continue
        if kind == "IMU":
            if getattr(m, "I", 0) == instance:
                acc.append((m.AccX, m.AccY, m.AccZ))
                acc_t.append(m.TimeUS * 1e-6)
            continue
        if getattr(m, "I", 0) != instance:
            continue
        field = np.array([m.MagX, m.MagY, m.MagZ], dtype=np.float64)
        ofs = np.array([m.OfsX, m.OfsY, m.OfsZ], dtype=np.float64)
        mot = np.array([getattr(m, "MOX", 0.0), getattr(m, "MOY", 0.0), getattr(m, "MOZ", 0.0)])
        dia = np.array([params.get(_param_name("DIA", instance, a), 0.0) for a in "XYZ"])
        odi = np.array([params.get(_param_name("ODI", instance, a), 0.0) for a in "XYZ"])
        scale = params.get(_param_name("SCALE", instance), 0.0)
        if not np.any(dia):  # ArduPilot: an unset diagonal means no soft-iron correction
            dia = np.ones(3)
        mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
        s = scale if _AP_MIN_SCALE <= scale <= _AP_MAX_SCALE else 1.0
        raw = np.linalg.solve(mat, field - mot) / s - ofs
        undone += int(np.any(ofs) or np.any(mot) or s != 1.0 or not np.allclose(mat, np.eye(3)))
        mags.append(raw)
        raw_logged.append(field)
        ts.append(m.TimeUS * 1e-6)
    if not mags:
        raise ReaderError(f"{path}: no MAG messages for instance {instance}")
    out = LogSamples(mag=np.asarray(mags), t=np.asarray(ts), unit="mG", source=f"MAG[{instance}]",
                     meta={"calibration_undone": undone > 0,
                           "logged_calibrated": np.asarray(raw_logged)})
    if acc:
        out.accel, out.accel_t, out.accel_unit = np.asarray(acc, dtype=np.float64), np.asarray(acc_t), "m/s^2"
    return out


# ---- ROS 2 -------------------------------------------------------------------------------------

def read_ros2(path: str, topic: Optional[str] = None, instance: int = 0) -> LogSamples:
    """``sensor_msgs/msg/MagneticField`` from a rosbag2 directory, .db3 or .mcap: tesla, the
    message's frame_id, time from header.stamp. ``topic`` picks one; else the ``instance``-th
    MagneticField topic in name order."""
    try:
        from pathlib import Path
        from rosbags.highlevel import AnyReader
    except ImportError as e:
        raise ReaderError("reading ROS 2 bags needs rosbags: pip install 'pymagcal[ros]'") from e
    p = Path(path)
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        p = p.parent
    try:
        reader = AnyReader([p])
        reader.open()
    except Exception as e:
        raise ReaderError(f"{path}: not a readable ROS 2 bag ({e})") from e
    try:
        mag_conns = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/MagneticField"]
        topics = sorted({c.topic for c in mag_conns})
        if topic is None:
            if instance >= len(topics):
                raise ReaderError(f"{path}: no sensor_msgs/msg/MagneticField topic #{instance} (found {topics})")
            topic = topics[instance]
        conns = [c for c in mag_conns if c.topic == topic]
        if not conns:
            raise ReaderError(f"{path}: no MagneticField topic '{topic}' (found {topics})")
        mag, ts, frame = [], [], None
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            mag.append((msg.magnetic_field.x, msg.magnetic_field.y, msg.magnetic_field.z))
            ts.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            frame = msg.header.frame_id
        out = LogSamples(mag=np.asarray(mag, dtype=np.float64).reshape(-1, 3), t=np.asarray(ts),
                         unit="T", source=topic, meta={"frame_id": frame})
        imu = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu"]
        if imu:
            acc, gyr, t_imu = [], [], []
            for conn, _, raw in reader.messages(connections=imu[:1]):
                msg = reader.deserialize(raw, conn.msgtype)
                a, g = msg.linear_acceleration, msg.angular_velocity
                acc.append((a.x, a.y, a.z))
                gyr.append((g.x, g.y, g.z))
                t_imu.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            out.accel, out.accel_t, out.accel_unit = np.asarray(acc), np.asarray(t_imu), "m/s^2"
            out.gyro, out.gyro_t, out.gyro_unit = np.asarray(gyr), np.asarray(t_imu), "rad/s"
        return out
    finally:
        reader.close()
