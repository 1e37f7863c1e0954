"""Magnetometer samples from logs, with time stamps and units made explicit.

Each reader returns a ``LogSamples``: ``mag`` (N, 3) float64 in ``unit``, ``t`` (N,) seconds,
and, where the log has them, ``accel`` / ``gyro`` with their own times and units.

PX4 ULog and ArduPilot DataFlash (binary ``.bin`` and text ``.log``) are read by the native
readers of the C++ tool (apps/log_ulog.cpp, apps/log_dataflash.cpp, compiled into the module:
``magcal fit flight.ulg`` and ``pymagcal.readers`` read a log alike); their tests compare them
with pyulog and pymavlink, which they no longer need:

- PX4 ULog: every instance of ``sensor_mag``, the driver's reading in gauss, in the board (FRD)
  frame, before PX4's calibration (``vehicle_magnetometer`` is already calibrated and is not what
  a calibration should be fitted to); logs from before ``sensor_mag`` was logged (about 2019)
  give ``sensor_combined.magnetometer_ga``. Accelerometer and gyro from ``sensor_combined``
  (m/s^2, rad/s).
- ArduPilot DataFlash: ``MAG`` (with its instance field ``I``) or ``MAG``/``MAG2``/``MAG3``
  (older firmware), which carry the field *after* the vehicle's calibration, in milligauss.
  ArduPilot (libraries/AP_Compass/AP_Compass_Backend.cpp, correct_field(); AP_Compass_Logging.cpp)
  first rotates the sensor's reading into the body frame (board orientation, the driver's
  rotation, COMPASS_ORIENT*), then corrects it: m = M (s (r + o)) + c, with o the offsets
  (COMPASS_OFS*, logged per message as OfsX..Z), s the scale (COMPASS_SCALE*, applied only inside
  [1/1.5, 1.5], else 1: Compass::have_scale_factor), M the symmetric matrix [[DIA_X, ODI_X,
  ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]] of COMPASS_DIA*/ODI* (an all-zero
  diagonal meaning identity), c the motor compensation added last (MOX..Z; MOfsX..Z in older
  messages). The reader undoes it, r = M^-1 (m - c) / s - o, with the parameters in force at
  each message (PARM messages): the raw field in the *body* frame (the rotation is not undone:
  a fixed rotation leaves the fit's locus an ellipsoid, and the body frame is where ArduPilot's
  own offsets live). Exact up to the log's int16 truncation. Accelerometer and gyro from the
  first IMU's ``IMU`` messages (m/s^2, rad/s).
- ``meta`` also holds ``instances`` (every magnetometer in the log), ``gps`` ((K, 6): time,
  latitude, longitude, altitude above mean sea level, fix type, UTC seconds or 0),
  ``attitude_t`` and ``attitude`` (ULog: the quaternion w, x, y, z of ``vehicle_attitude``;
  DataFlash: ``ATT`` roll, pitch, yaw in degrees; ``attitude_form`` says which),
  ``battery_t`` / ``battery_current`` (A) and ``params`` (the last value of each parameter).
- Damage is reported, not hidden: ``meta["truncated"]`` (the file ends inside a message),
  ``meta["damaged"]`` / ``meta["damaged_bytes"]`` (messages skipped and resynchronised after) and
  ``meta["warnings"]`` (each also issued as a ``LogWarning``).
- ROS 2 bags (sqlite3 or MCAP) and ROS 1 bags (``pymagcal[ros]``, rosbags):
  ``sensor_msgs/(msg/)MagneticField`` in tesla (REP 145 / the message definition), time from the
  message header; IMU from ``sensor_msgs/Imu`` (m/s^2, rad/s). A ROS 2 bag that carries no
  message definitions (sqlite3 bags written before ROS 2 Iron) is decoded with the Humble
  definitions of the standard messages.
- CSV: the C++ CLI's rules (a header line, named columns, rows with NaN/Inf skipped).

A path of ``-`` reads standard input (ULog, DataFlash binary or text: the format from the
bytes; a ROS bag is a directory or a database and cannot come from a pipe).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import warnings
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

# Nanotesla per unit: exact in double, so that a conversion is the C++ tool's to the bit
# (apps/log_input.cpp divides the same factors).
_NANOTESLA = {"T": 1e9, "mT": 1e6, "uT": 1e3, "nT": 1.0, "G": 1e5, "mG": 1e2}


class ReaderError(ValueError):
    """A log that cannot be read (missing extra, no magnetometer, malformed file)."""


class LogWarning(UserWarning):
    """Damage or an oddity in a log that was read anyway (``LogSamples.meta["warnings"]``)."""


def unit_factor(from_unit: str, to_unit: str) -> float:
    """Multiplier taking values in ``from_unit`` to ``to_unit`` (T, mT, uT, nT, G, mG)."""
    try:
        return _NANOTESLA[from_unit] / _NANOTESLA[to_unit]
    except KeyError as e:
        raise ReaderError(f"unknown unit {e.args[0]!r}; known: {sorted(_NANOTESLA)}") from None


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


_KNOWN = ("pymagcal reads CSV text, PX4 ULog (.ulg, starting with 'ULog' 01 12 35), ArduPilot "
          "DataFlash (.bin starting with A3 95, or a text .log with 'FMT, ...' lines), ROS 2 bags "
          "(a directory, .db3 or .mcap) and ROS 1 bags (.bag)")


def _head(path: str, size: int = 4096) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError as e:
        raise ReaderError(f"cannot open '{path}'") from e


def detect_bytes(head: bytes, name: str = "") -> str:
    """The format of a log from its first bytes (and, where they do not settle it, its
    ``name``), by the C++ tool's rules (apps/log_format.cpp): one of 'csv', 'ulog', 'dataflash',
    'dataflash_text', 'ros1', 'ros2' (MCAP or SQLite) and 'unknown' (a binary none of these, or
    text under a binary format's name)."""
    from . import _core
    kind = _core.detect_log_format(bytes(head[:4096]), name)
    return "ros2" if kind in ("mcap", "sqlite") else kind


def detect(path: str) -> str:
    """The format of the log at ``path`` (see detect_bytes; a directory is a ROS 2 bag)."""
    if os.path.isdir(path):
        return "ros2"
    return detect_bytes(_head(path), path)


def _data(source: Union[str, bytes, bytearray, memoryview]) -> Tuple[bytes, str]:
    """(the bytes, a label for messages) of a path, '-' (standard input) or bytes."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source), "<bytes>"
    if source == "-":
        return sys.stdin.buffer.read(), "<stdin>"
    try:
        with open(source, "rb") as f:
            return f.read(), source
    except OSError as e:
        raise ReaderError(f"cannot open '{source}'") from e


def read(path: str, instance: int = 0) -> LogSamples:
    """Reads any supported log (not CSV: see read_csv) by its detected format; ``-`` is
    standard input."""
    if path == "-":
        data, label = _data(path)
        kind = detect_bytes(data, "")
    else:
        kind, label = detect(path), path
    if kind in ("ulog", "dataflash", "dataflash_text"):
        if path != "-":
            data, label = _data(path)  # a ROS bag is never read whole
        return _read_native(data, label, kind, instance)
    if kind in ("ros1", "ros2"):
        if path == "-":
            raise ReaderError(f"{label}: a ROS bag cannot be read from standard input; give its path")
        return read_ros2(path, instance=instance)
    if kind == "csv":
        raise ReaderError(f"'{label}' is CSV text: read it with read_csv")
    raise ReaderError(f"{label}: not a log pymagcal reads: {_KNOWN}")


# ---- CSV ---------------------------------------------------------------------------------------

def find_field_columns(header: Sequence[str], dim: int = 3) -> Tuple[List[str], str]:
    """The ``dim`` magnetometer columns of a CSV header found by their common names, as
    ``magcal fit`` finds them without --columns (apps/csv.hpp, the same code): per axis a of x,
    y, z, case ignored and a space read as '_', m<a>, mag<a>, mag_<a>, mag.<a>, m_<a>,
    magnetometer_<a>, magnetometer.<a>, magnetic_field_<a>, magnetic_field.<a>, field_<a>,
    field.<a>, then plain x, y, z; each with an optional unit suffix (_uT, _nT, _mG, _G, _T,
    [uT], (uT)) the same on every axis. Returns (names, unit or ""); raises ReaderError listing
    the header otherwise."""
    from . import _core
    r = _core.find_field_columns([str(h) for h in header], int(dim))
    if r["error"] is not None:
        raise ReaderError(r["error"])
    return list(r["names"]), r["unit"]


def read_csv(path: str, columns: Optional[Sequence[str]] = None, unit: str = "nT",
             window: Optional[Tuple[float, float]] = None, strict: bool = False,
             dim: int = 3) -> LogSamples:
    """A CSV of readings by ``magcal fit``'s reader (apps/csv.cpp, compiled into the module: the
    same rules and messages): a header line of unique names, comma-separated cells, blank lines
    ignored; rows with a non-finite field cell skipped (or, ``strict``, refused); ``window``
    keeps rows whose ``t`` (or ``t_s``) lies in [t0, t1]. ``columns`` None: the ``dim`` field
    columns found by name (find_field_columns()); the unit their names carry, if any, is the
    result's ``unit`` (else ``unit``) and ``meta["named_unit"]``; ``meta["columns"]`` names the
    columns read. ``-`` reads standard input."""
    from . import _core
    if path != "-" and not os.path.isfile(path):
        raise ReaderError(f"cannot open '{path}'")
    t0, t1 = (None, None) if window is None else (float(window[0]), float(window[1]))
    r = _core.load_csv(path, [] if columns is None else [str(c) for c in columns], int(dim), t0, t1,
                       bool(strict))
    if r["error"] is not None:
        raise ReaderError(r["error"])
    named_unit = r["unit"]
    return LogSamples(mag=r["values"], t=r["t"], unit=named_unit or unit, source=path,
                      meta={"rows": r["rows"], "skipped_rows": r["skipped"],
                            "first_skipped_line": r["first_skipped_line"], "in_window": r["in_window"],
                            "columns": list(r["names"]), "named_unit": named_unit,
                            "time_column": r["time_column"]})


# ---- PX4 ULog and ArduPilot DataFlash: the C++ tool's readers --------------------------------

def _read_native(data: bytes, label: str, kind: str, instance: int) -> LogSamples:
    from . import _core
    r = _core.read_log(data, kind, True)
    if r["error"] is not None:
        raise ReaderError(f"{label}: {r['error']}")
    # The reader's warnings and the damage, in the C++ tool's words (apps/log_input.cpp).
    notes = list(r["warnings"])
    if r["damaged"] > 0:
        notes.append(f"{r['damaged']} damaged message(s) skipped ({r['damaged_bytes']} bytes): "
                     "the readings in them are lost")
    if r["truncated"]:
        notes.append("the log ends inside a message (a truncated file): the readings before it are used")
    for w in notes:
        warnings.warn(f"{label}: {w}", LogWarning, stacklevel=3)
    mags = r["mags"]
    found = [m for m in mags if m["instance"] == instance and len(m["t"])]
    if not found:
        # The C++ tool's message (apps/log_input.cpp).
        have = ", ".join(f"{m['instance']} ({m['source']}, {len(m['t'])} readings)" for m in mags) or "none"
        where = ("ULog (instances: " + have + "; read from sensor_mag, or sensor_combined.magnetometer_ga"
                 if kind == "ulog" else f"{r['format']} log (instances: {have}; read from MAG, MAG2, MAG3")
        damage = "; the log is truncated or damaged" if r["truncated"] or r["damaged"] else ""
        raise ReaderError(f"{label}: no magnetometer instance {instance} in this {where}{damage})")
    m = found[0]
    meta: Dict[str, Any] = {
        "format": r["format"], "instance": m["instance"],
        "device_id": int(m["device_id"]) if kind == "ulog" else None,
        "instances": [{"instance": x["instance"], "source": x["source"], "samples": len(x["t"]),
                       "device_id": int(x["device_id"])} for x in mags],
        "messages": r["messages"], "damaged": r["damaged"], "damaged_bytes": r["damaged_bytes"],
        "truncated": r["truncated"], "warnings": notes, "params": r["params"],
        "gps": r["gps"], "attitude_t": r["attitude_t"],
        "attitude": r["attitude"] if kind == "ulog" else r["attitude"][:, :3],
        "attitude_form": "quaternion_wxyz" if kind == "ulog" else "roll_pitch_yaw_deg",
        "battery_t": r["battery_t"], "battery_current": r["battery_current"]}
    if kind != "ulog":
        meta["calibration_undone"] = int(m["undone"])  # readings whose logged calibration was undone
        meta["not_undone"] = int(m["not_undone"])
    out = LogSamples(mag=m["xyz"], t=m["t"], unit=m["unit"], source=m["source"], meta=meta)
    if len(r["imu_t"]):
        out.accel, out.accel_t, out.accel_unit = r["accel"], r["imu_t"], "m/s^2"
        out.gyro, out.gyro_t, out.gyro_unit = r["gyro"], r["imu_t"], "rad/s"
        meta["imu_source"] = r["imu_source"]
    return out


def read_ulog(path: Union[str, bytes], instance: int = 0) -> LogSamples:
    """``sensor_mag`` (multi-instance ``instance``) of a PX4 ULog: gauss, board frame, raw;
    ``sensor_combined.magnetometer_ga`` for a log without it. ``path``: a file, ``-``
    (standard input) or the log's bytes."""
    data, label = _data(path)
    if detect_bytes(data, "" if label.startswith("<") else label) != "ulog":
        raise ReaderError(f"{label}: not a ULog (a ULog starts with the bytes 'ULog' 01 12 35)")
    return _read_native(data, label, "ulog", instance)


def read_dataflash(path: Union[str, bytes], instance: int = 0) -> LogSamples:
    """``MAG`` (instance ``I``, or ``MAG2``/``MAG3``) of an ArduPilot DataFlash log, binary or
    text, with the vehicle's calibration undone (see the module comment): raw readings in
    milligauss, body frame. ``path``: a file, ``-`` (standard input) or the log's bytes."""
    data, label = _data(path)
    kind = detect_bytes(data, "" if label.startswith("<") else label)
    if kind not in ("dataflash", "dataflash_text"):
        raise ReaderError(f"{label}: not a DataFlash log (binary: it starts with the bytes A3 95; "
                          "text: lines 'FMT, ...' describe its messages)")
    return _read_native(data, label, kind, instance)


# ---- ROS 2 -------------------------------------------------------------------------------------

def read_ros2(path: str, topic: Optional[str] = None, instance: int = 0) -> LogSamples:
    """``sensor_msgs/msg/MagneticField`` from a rosbag2 directory, .db3 or .mcap, or a ROS 1
    .bag: tesla, the message's frame_id, time from header.stamp. ``topic`` picks one; else the
    ``instance``-th MagneticField topic in name order. A ROS 2 bag without message definitions
    (before Iron) is decoded with ROS 2 Humble's standard messages."""
    try:
        import tempfile
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as e:
        raise ReaderError("reading ROS bags needs rosbags: pip install 'pymagcal[ros]'") from e
    p = Path(path)
    if not p.exists():
        raise ReaderError(f"cannot open '{path}'")
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        p = p.parent
    with contextlib.ExitStack() as stack:
        if p.is_file() and p.suffix != ".bag" and detect(str(p)) == "ros1":
            # rosbags takes a ROS 1 bag by its suffix: a link under the name it expects.
            link = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "log.bag"
            link.symlink_to(p.resolve())
            p = link
        # The libraries' own chatter goes to stderr, never into a JSON on stdout.
        stack.enter_context(contextlib.redirect_stdout(sys.stderr))
        return _read_rosbag(p, path, topic, instance,
                            lambda paths: AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE)))


def _cdr_stamped_vectors(raws: Sequence[bytes], offsets: Sequence[int]) -> Optional[Tuple[Any, ...]]:
    """The header stamps (s), frame_id and the float64 3-vectors at ``offsets`` (bytes after the
    header, aligned) of ROS 2 messages that begin with a std_msgs/Header, decoded from their
    little-endian CDR bytes at once (numpy) instead of one message at a time. CDR (OMG XCDR1, as
    rosbag2 stores ROS 2 messages): a 4-byte encapsulation header (00 01: little endian), then
    stamp.sec int32, stamp.nanosec uint32, frame_id as a uint32 length (with its NUL) and its
    bytes, then float64s aligned to 8 bytes from the end of the encapsulation header. None when a
    message is not such (the caller deserialises them one by one)."""
    n = len(raws)
    if n == 0:
        return None
    stamps = np.empty(n)
    vectors = [np.empty((n, 3)) for _ in offsets]
    frame = None
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        length = int(length)
        if length < 16:
            return None
        rows = np.flatnonzero(lengths == length)
        joined = b"".join(raws) if len(rows) == n else b"".join([raws[i] for i in rows])
        a = np.frombuffer(joined, dtype=np.uint8).reshape(len(rows), length)
        if not (np.all(a[:, 0] == 0) and np.all(a[:, 1] == 1)):
            return None
        sec = a[:, 4:8].copy().view("<i4").ravel()
        nsec = a[:, 8:12].copy().view("<u4").ravel()
        name = a[:, 12:16].copy().view("<u4").ravel().astype(np.int64)
        start = 4 + (name + 12 + 7) // 8 * 8  # 16 + name bytes, aligned to 8 after the encapsulation
        idx = rows
        stamps[idx] = sec + 1e-9 * nsec
        for k in np.unique(start):
            sel = start == k
            if k + max(offsets) + 24 > length:
                return None
            for v, off in zip(vectors, offsets):
                v[idx[sel]] = a[sel, k + off:k + off + 24].copy().view("<f8")
        if frame is None:
            raw0 = bytes(raws[rows[0]])
            frame = raw0[16:16 + max(0, int(name[0]) - 1)].decode("utf-8", errors="replace")
    return stamps, frame, vectors


_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _mcap_messages(path: Any, topics: Sequence[str]) -> Optional[List[Tuple[int, bytes]]]:
    """(log_time, data) of the messages on ``topics`` in an MCAP file, read after the MCAP
    specification (mcap.dev/spec, version 0: records of an opcode byte, a uint64 length and the
    content; Channel 0x04, Message 0x05, Chunk 0x06, Footer 0x02), or None where this reader does
    not go (a compressed chunk, a malformed record, another message encoding than CDR)."""
    import struct
    data = path.read_bytes()
    if not data.startswith(_MCAP_MAGIC):
        return None
    u16, u32, u64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
    wanted = set(topics)
    channels: Dict[int, bool] = {}  # id -> one of the topics
    out: List[Tuple[int, bytes]] = []

    def text(at: int) -> Tuple[str, int]:
        n = u32.unpack_from(data, at)[0]
        return data[at + 4:at + 4 + n].decode("utf-8", errors="replace"), at + 4 + n

    def scan(pos: int, end: int) -> bool:
        while pos + 9 <= end:
            op = data[pos]
            length = u64.unpack_from(data, pos + 1)[0]
            c = pos + 9
            if c + length > end:
                return False
            if op == 0x04:  # Channel: id, schema id, topic, message encoding, metadata
                cid = u16.unpack_from(data, c)[0]
                topic, at = text(c + 4)
                encoding, _ = text(at)
                if topic in wanted and encoding != "cdr":
                    return False
                channels[cid] = topic in wanted
            elif op == 0x05:  # Message: channel id, sequence, log time, publish time, data
                if channels.get(u16.unpack_from(data, c)[0], False):
                    out.append((u64.unpack_from(data, c + 6)[0], data[c + 22:c + length]))
            elif op == 0x06:  # Chunk: start, end, uncompressed size and crc, compression, records
                compression, at = text(c + 28)
                if compression:
                    return False
                records = u64.unpack_from(data, at)[0]
                if not scan(at + 8, at + 8 + records):
                    return False
            elif op == 0x02:  # Footer
                return True
            pos = c + length
        return True

    try:
        if not scan(len(_MCAP_MAGIC), len(data)):
            return None
    except (struct.error, IndexError):
        return None
    return out


def _raw_messages(reader: Any, conns: Sequence[Any]) -> List[Any]:
    """The raw bytes of the messages of ``conns`` in time order. An uncompressed sqlite3 ROS 2
    bag is queried with Python's sqlite3 directly, and an MCAP one with uncompressed chunks read
    by _mcap_messages() (rosbags yields messages one by one in Python, most of a read's time);
    anything else, or a count that differs from the bag's own, through rosbags."""
    import sqlite3
    from pathlib import Path
    if reader.is2 and len(reader.readers) == 1 and not reader.readers[0].compression_mode:
        bag = Path(reader.readers[0].path)
        files = sorted(bag.glob("*.db3")) if bag.is_dir() else []
        want = sum(int(c.msgcount) for c in conns)
        topics = sorted({c.topic for c in conns})
        mcaps = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
        if mcaps and not files:
            found: List[Tuple[int, bytes]] = []
            for f in mcaps:
                part = _mcap_messages(f, topics)
                if part is None:
                    found = []
                    break
                found += part
            if found and len(found) == want:
                order = np.argsort(np.fromiter((m[0] for m in found), dtype=np.uint64, count=len(found)),
                                   kind="stable")
                return [found[i][1] for i in order]
        rows: List[Any] = []
        try:
            for f in files:
                with contextlib.closing(sqlite3.connect(f"file:{f}?mode=ro", uri=True)) as db:
                    rows += db.execute(
                        "SELECT messages.timestamp, messages.data FROM messages JOIN topics ON "
                        "messages.topic_id = topics.id WHERE topics.name IN (%s) ORDER BY messages.timestamp"
                        % ",".join("?" * len(topics)), topics).fetchall()
        except sqlite3.Error:
            rows = []
        if files and len(rows) == want:
            if len(files) > 1:
                order = np.argsort(np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows)), kind="stable")
                rows = [rows[i] for i in order]
            return [r[1] for r in rows]
    return [raw for _, _, raw in reader.messages(connections=conns)]


def _read_rosbag(p: Any, path: str, topic: Optional[str], instance: int, open_reader: Any) -> LogSamples:
    try:
        reader = open_reader([p])
        reader.open()
    except Exception as e:
        kind = "ROS 1" if p.suffix == ".bag" else "ROS 2"
        raise ReaderError(f"{path}: not a readable {kind} bag ({e})") from e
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
        raws = _raw_messages(reader, conns)
        fast = _cdr_stamped_vectors(raws, [0]) if reader.is2 else None
        if fast is not None:
            ts, frame, (mag,) = fast
        else:
            mag, ts, frame = [], [], None
            for raw in raws:
                msg = reader.deserialize(raw, conns[0].msgtype)
                mag.append((msg.magnetic_field.x, msg.magnetic_field.y, msg.magnetic_field.z))
                ts.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                frame = msg.header.frame_id
        out = LogSamples(mag=np.asarray(mag, dtype=np.float64).reshape(-1, 3), t=np.asarray(ts, dtype=np.float64),
                         unit="T", source=topic, meta={"frame_id": frame})
        imu = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu"]
        if imu:
            raws = _raw_messages(reader, imu[:1])
            # sensor_msgs/msg/Imu after its header: orientation (4), its covariance (9),
            # angular_velocity (3) at byte 104, its covariance (9), linear_acceleration at 200.
            fast = _cdr_stamped_vectors(raws, [104, 200]) if reader.is2 else None
            if fast is not None:
                t_imu, _, (gyr, acc) = fast
            else:
                acc, gyr, t_imu = [], [], []
                for raw in raws:
                    msg = reader.deserialize(raw, imu[0].msgtype)
                    a, g = msg.linear_acceleration, msg.angular_velocity
                    acc.append((a.x, a.y, a.z))
                    gyr.append((g.x, g.y, g.z))
                    t_imu.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            out.accel, out.accel_t, out.accel_unit = np.asarray(acc), np.asarray(t_imu), "m/s^2"
            out.gyro, out.gyro_t, out.gyro_unit = np.asarray(gyr), np.asarray(t_imu), "rad/s"
        return out
    finally:
        reader.close()
