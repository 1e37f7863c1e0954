"""pymagcal.export(): a calibration written as an autopilot's parameters (ArduPilot, PX4,
Betaflight, iNav, ROS 2) by the conversion of ``magcal export`` itself (apps/export.cpp,
compiled into ``pymagcal._core``): one implementation, so that the text is the C++ tool's.

This module reads the calibration (a ``Calibration``, or a dict or JSON file as ``magcal fit``
writes it, by ``magcal export``'s own reader, apps/calibration_file.cpp, also compiled in), checks the
arguments' types and wraps the result. What the firmware cannot carry (an offset beyond a
bound, a rotation in the correction, a 2-D calibration, a missing unit) comes back as a value,
``ExportResult.ok`` False with the exporter's reason; ``raise_for_status()`` raises
``ExportError``. The reasons are the exporter's own text, which names the options of
``magcal export`` (``--units`` is ``unit=``, ``--index`` is ``index=``, ...).
"""

from __future__ import annotations

import math
import operator
import os
from typing import Any, Dict, List, NamedTuple, Optional, Tuple, Union

import numpy as np

from . import _core

#: What ``to`` names: ArduPilot .parm, PX4 QGroundControl .params, PX4 shell ``param set``
#: lines, Betaflight and iNav CLI ``set`` lines, ROS 2 parameter YAML.
FIRMWARES = ("ardupilot", "px4", "px4-shell", "betaflight", "inav", "ros2")

#: The data units the exporter converts from (apps/export.cpp tesla_per_unit()).
UNITS = ("nT", "uT", "mG", "G", "T")


class ExportError(ValueError):
    """A calibration the firmware's parameters cannot carry, raised by
    ``ExportResult.raise_for_status()``; ``firmware`` and ``reason`` (the exporter's text)."""

    def __init__(self, firmware: str, reason: str) -> None:
        super().__init__(f"cannot export to {firmware}: {reason}")
        self.firmware = firmware
        self.reason = reason


class CalibrationFileError(ValueError):
    """A calibration dict or file that ``magcal export`` would refuse to read (exit 2), with
    its message: the name (the path, or "calibration" for a dict), then what is wrong."""


class ExportParameter(NamedTuple):
    name: str
    value: float
    integer: bool  #: written without a fraction (QGC type 6, INT32)


class ExportResult:
    """What ``export()`` returns: ``ok``; ``reason`` (one line, when not ok); ``params``
    (``ExportParameter`` name, value, integer, in the file's order); ``warnings`` (accepted but
    worth saying; also ``#`` comments in the text); ``text`` (the file, when ok); ``firmware``."""

    def __init__(self, firmware: str, result: Dict[str, Any]) -> None:
        self.firmware: str = firmware
        self.ok: bool = bool(result["ok"])
        self.reason: str = result["reason"]
        self.params: List[ExportParameter] = [ExportParameter(n, float(v), bool(i))
                                              for n, v, i in result["params"]]
        self.warnings: List[str] = list(result["warnings"])
        self.text: str = result["text"]

    def raise_for_status(self) -> "ExportResult":
        """Returns self when ok, else raises ExportError with the exporter's reason."""
        if not self.ok:
            raise ExportError(self.firmware, self.reason)
        return self

    def as_dict(self) -> Dict[str, Any]:
        return {"firmware": self.firmware, "ok": self.ok, "reason": self.reason,
                "params": [p._asdict() for p in self.params], "warnings": list(self.warnings),
                "text": self.text}

    def __repr__(self) -> str:
        if not self.ok:
            return f"ExportResult(firmware={self.firmware!r}, ok=False, reason={self.reason!r})"
        return (f"ExportResult(firmware={self.firmware!r}, ok=True, params={len(self.params)}, "
                f"warnings={len(self.warnings)})")


# ---- reading a calibration as magcal export does (apps/calibration_file.cpp) -----------------

def _plain(v: Any) -> Any:
    """``v`` with numpy arrays and scalars as the lists and numbers JSON holds."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _read(source: Any, name: str) -> Tuple[np.ndarray, np.ndarray, str, float]:
    """magcal export's reading of a calibration (apps/calibration_file.cpp parse_calibration(),
    compiled into the module: the same checks and messages): the hard iron, correction, unit
    ("" when not given) and field strength (NaN when not given)."""
    r = _core.read_calibration(source, name)
    if r["error"] is not None:
        raise CalibrationFileError(r["error"])
    return (np.asarray(r["hard_iron"], dtype=np.float64), np.asarray(r["correction"], dtype=np.float64),
            r["unit"], float(r["field"]))


def read_calibration_file(path: Union[str, "os.PathLike[str]"]) -> Tuple[np.ndarray, np.ndarray, str, float]:
    """The hard iron, correction, unit ("" when not given) and field strength (NaN when not
    given) of a calibration file as ``magcal export`` reads it; CalibrationFileError with its
    message when it would refuse the file, OSError when the file cannot be opened."""
    name = os.fspath(path)
    with open(name, "rb") as f:
        raw = f.read()
    return _read(raw, name)


def _calibration_input(calibration: Any) -> Tuple[np.ndarray, np.ndarray, str, float]:
    from . import Calibration
    if isinstance(calibration, Calibration):
        calibration.raise_for_status()
        b = np.asarray(calibration.hard_iron, dtype=np.float64)
        w = np.asarray(calibration.correction, dtype=np.float64)
        if b.ndim != 1 or b.shape[0] not in (2, 3) or w.shape != (b.shape[0], b.shape[0]):
            raise ValueError(f"the calibration's hard_iron must be (2,) or (3,) and its correction square "
                             f"of that size; got {b.shape} and {w.shape}")
        f = float(calibration.field_strength)
        return b, w, calibration.unit or "", f if math.isfinite(f) else math.nan
    if isinstance(calibration, dict):
        return _read(_plain(calibration), "calibration")
    if isinstance(calibration, (str, os.PathLike)):
        return read_calibration_file(calibration)
    raise TypeError("calibration must be a pymagcal.Calibration, a dict or the path of a JSON file "
                    f"as magcal fit writes it, not {type(calibration).__name__}")


def _int_arg(name: str, v: Any, bits: int = 32) -> int:
    try:
        i = operator.index(v)
    except TypeError:
        raise TypeError(f"{name} must be an integer, not {type(v).__name__}") from None
    if not -(1 << (bits - 1)) <= i < (1 << (bits - 1)):
        raise ValueError(f"{name} is out of range: {i}")
    return i


def _float_arg(name: str, v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, not {v!r}") from None


def convert(hard_iron: np.ndarray, correction: np.ndarray, unit: str, field: float, to: str, *,
            index: Optional[int] = None, device_id: Optional[int] = None,
            rotation: Optional[int] = None, sys_id: int = 1, lsb_per_gauss: Optional[float] = None,
            offsets_only: bool = False, ros_node: str = "/**", rotation_tolerance_deg: float = 0.1,
            soft_iron_tolerance: float = 0.01, ardupilot_offs_max: float = 1800.0) -> ExportResult:
    """magcal_cli::export_calibration() of b, W, the unit ("": not known) and the field (NaN:
    not known); what export() and the command line call once they have read the calibration."""
    if to not in FIRMWARES:
        raise ValueError(f"to must be one of {', '.join(FIRMWARES)}; got {to!r}")
    if not isinstance(ros_node, str):
        raise TypeError(f"ros_node must be a str, not {type(ros_node).__name__}")
    r = _core.export_calibration(
        [float(x) for x in np.asarray(hard_iron, dtype=np.float64).reshape(-1)],
        [[float(x) for x in row] for row in np.asarray(correction, dtype=np.float64)],
        unit, float(field), to, -1 if index is None else _int_arg("index", index),
        None if device_id is None else _int_arg("device_id", device_id, 64),
        None if rotation is None else _int_arg("rotation", rotation), _int_arg("sys_id", sys_id),
        math.nan if lsb_per_gauss is None else _float_arg("lsb_per_gauss", lsb_per_gauss),
        bool(offsets_only), ros_node, _float_arg("rotation_tolerance_deg", rotation_tolerance_deg),
        _float_arg("soft_iron_tolerance", soft_iron_tolerance),
        _float_arg("ardupilot_offs_max", ardupilot_offs_max))
    return ExportResult(to, r)


def export(calibration: Any, to: str = "ardupilot", *, unit: Optional[str] = None,
           index: Optional[int] = None, device_id: Optional[int] = None,
           rotation: Optional[int] = None, sys_id: int = 1, lsb_per_gauss: Optional[float] = None,
           offsets_only: bool = False, ros_node: str = "/**", rotation_tolerance_deg: float = 0.1,
           soft_iron_tolerance: float = 0.01, ardupilot_offs_max: float = 1800.0) -> ExportResult:
    """The calibration as ``to``'s parameters, by ``magcal export``'s conversion (the same text).

    ``calibration``: a ``Calibration`` (ok: else CalibrationError), or a dict or the path of a
    JSON file as ``magcal fit`` writes it (read with ``magcal export``'s checks: a status other
    than "ok", a missing key, a non-finite number, a singular correction raise
    CalibrationFileError, a ValueError). ``to``: one of FIRMWARES. ``unit``: the data's unit
    (nT, uT, mG, G, T), overriding the calibration's (``Calibration.unit``, the file's
    "unit"); ArduPilot, PX4, Betaflight and iNav need one. The options are ``magcal export``'s:
    ``index`` (compass slot: ArduPilot 1-3, PX4 0-3; None: the first), ``device_id`` and
    ``rotation`` (PX4 CAL_MAGn_ID, CAL_MAGn_ROT; None: not written), ``sys_id`` (PX4 .params),
    ``lsb_per_gauss`` (Betaflight, iNav: the sensor's counts per gauss), ``offsets_only`` and
    ``soft_iron_tolerance`` (Betaflight, iNav), ``ros_node`` (ROS 2),
    ``rotation_tolerance_deg`` (ArduPilot, PX4: the rotation in W = R S that may be dropped),
    ``ardupilot_offs_max`` (COMPASS_OFFS_MAX, mG). docs/guide/autopilot-export.md gives the
    formulas and bounds.

    Returns an ExportResult; a calibration the firmware cannot carry is ``ok`` False with the
    reason (``raise_for_status()`` raises ExportError). Raises ValueError or TypeError for
    arguments that allow no result (an unknown firmware or unit, wrong shapes).
    """
    if to not in FIRMWARES:
        raise ValueError(f"to must be one of {', '.join(FIRMWARES)}; got {to!r}")
    b, w, cal_unit, field = _calibration_input(calibration)
    if unit is not None:
        if unit not in UNITS:
            raise ValueError(f"unit must be one of {', '.join(UNITS)} or None; got {unit!r}")
        cal_unit = unit
    return convert(b, w, cal_unit, field, to, index=index, device_id=device_id, rotation=rotation,
                   sys_id=sys_id, lsb_per_gauss=lsb_per_gauss, offsets_only=offsets_only,
                   ros_node=ros_node, rotation_tolerance_deg=rotation_tolerance_deg,
                   soft_iron_tolerance=soft_iron_tolerance, ardupilot_offs_max=ardupilot_offs_max)
