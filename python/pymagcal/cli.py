"""``python -m pymagcal fit FILE``: the ``magcal fit`` command of the C++ CLI, on a CSV or a
flight-controller / robot log, printing the same JSON (apps/cmd_fit.cpp) with, for a log, a
``log`` entry saying what was read. ``--plot FILE.png`` draws the locus before and after and the
visited cells (matplotlib). ``--export FIRMWARE`` writes the calibration as that firmware's
parameters at the end, as ``magcal fit --export`` does.

``python -m pymagcal export CALIB --to FIRMWARE``: ``magcal export`` (apps/cmd_export.cpp), the
same options, messages and text (the conversion is the C++ one, pymagcal.export()).

Exit codes as the C++ CLI: 0 a calibration, 3 none could be fitted (export: the firmware cannot
carry it), 2 a usage error.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import Calibration, GeomagError, calibration_window, field as reference_field, fit as fit_samples
from . import _core, readers
from ._export import FIRMWARES, UNITS, CalibrationFileError, ExportResult, convert, read_calibration_file

EXIT_OK, EXIT_USAGE, EXIT_CANNOT_CALIBRATE = 0, 2, 3
_NT_PER_UNIT = {"nT": 1.0, "uT": 1000.0, "mG": 100.0, "G": 1.0e5, "T": 1.0e9}


class UsageError(Exception):
    pass


def _axis(i: int) -> str:
    return "xyz"[i] if 0 <= i < 3 else "?"


_LAYOUT = {
    (3, "sphere"): "b_x b_y b_z s", (3, "axis"): "b_x b_y b_z A_xx A_yy A_zz",
    (3, "full"): "b_x b_y b_z A_xx A_yy A_zz A_xy A_xz A_yz",
    (2, "sphere"): "b_x b_y s", (2, "axis"): "b_x b_y A_xx A_yy", (2, "full"): "b_x b_y A_xx A_yy A_xy",
}


def _refinement_json(r: Dict[str, Any], j: Dict[str, Any]) -> None:
    """apps/cmd_fit.cpp, refinement_json()."""
    s = r.get("refinement") or {}
    refined = bool(s.get("refined", False))
    j["refined"] = refined
    j["termination"] = s.get("termination", "not_run")
    j["iterations"] = int(s.get("iterations", 0))
    j["loss"] = s.get("loss", "none")
    j["outliers"] = int(s.get("outliers", 0))
    j["start_reweightings"] = int(s.get("start_reweightings", 0))
    j["starts"] = int(s.get("starts", 0))
    j["second_start_kept"] = bool(s.get("second_start_kept", False))
    j["spikes"] = s.get("spikes")
    j["prior"] = bool(s.get("prior", False))
    ok = r["status"] == "ok"
    if j["prior"] and refined and ok:
        j["prior_share"] = s["prior_share"]
        j["prior_determined"] = bool(s["prior_determined"])
        ds = s.get("data_hard_iron_sigma")
        j["data_hard_iron_sigma"] = list(ds) if ds is not None else None
    if refined and ok:
        j["cost_initial"] = s["initial_cost"]
        j["cost_final"] = s["final_cost"]
        j["noise_sigma"] = s["noise_sigma"] if math.isfinite(s["noise_sigma"]) else None
    cov = r.get("covariance")
    known = ok and r.get("covariance_known") and cov is not None and all(
        math.isfinite(x) for row in cov for x in row)
    if not known:
        j["hard_iron_sigma"] = None
        j["correction_sigma"] = None
        j["covariance"] = None
        return
    j["hard_iron_sigma"] = list(r["hard_iron_sigma"])
    j["correction_sigma"] = [list(row) for row in r["correction_sigma"]]
    j["covariance"] = {"layout": _LAYOUT[(r["dim"], r["model"])], "matrix": [list(row) for row in cov]}


def _result_json(r: Dict[str, Any]) -> Dict[str, Any]:
    """apps/cmd_fit.cpp, result_json()."""
    j: Dict[str, Any] = {
        "status": r["status"], "reason": r["reason"], "reason_code": r["reason_code"],
        "model": r["model"], "dim": r["dim"], "samples": r["samples"],
    }
    if r["status"] != "ok":
        for key in ("hard_iron", "correction", "scale_factors", "field", "residual_rms", "residual_max"):
            j[key] = None
        j["coverage"] = r["coverage"] if math.isfinite(r["coverage"]) else None
        _refinement_json(r, j)
        return j
    j["hard_iron"] = list(r["hard_iron"])
    j["correction"] = [list(row) for row in r["correction"]]
    j["scale_factors"] = list(r["scale_factors"])
    j["field"] = r["field"]
    j["residual_rms"] = r["residual_rms"]
    j["residual_max"] = r["residual_max"]
    j["coverage"] = r["coverage"]
    _refinement_json(r, j)
    return j


def _diagnostics_json(d: Dict[str, Any], dim: int, field: float, field_source: str,
                      unit: str) -> Dict[str, Any]:
    """apps/cmd_fit.cpp, diagnostics_json(): the same keys, numbers and messages."""
    j: Dict[str, Any] = {
        "cells_visited": d["cells_visited"], "cells_total": d["cells_total"],
        "cell_fraction": d["cell_fraction"], "sides_visited": d["sides_visited"],
        "sides_total": 2 * dim, "noise_sigma": d["noise_sigma"], "radius": d["radius"],
    }
    if d["bound_ok"]:
        j["hard_iron_sigma_crlb"] = list(d["hard_iron_sigma_crlb"])
        j["fisher_condition"] = d["fisher_condition"]
        j["weakest_direction"] = list(d["weakest_direction"])
        j["weakest_sigma"] = d["weakest_sigma"]
        j["advice"] = (f"rotate about {_axis(d['rotate_about_axis'])} to excite {_axis(d['weakest_axis'])}"
                       if dim == 3 else "swing the sensor through a wider arc of heading")
    else:
        j["hard_iron_sigma_crlb"] = None
    warnings: List[Dict[str, Any]] = []
    for code in d["warnings"]:
        x: Dict[str, Any] = {"code": code}
        if code == "unit_mismatch":
            text = ("the data's own radius is %.4g against a field of %.6g: a factor of %.3g"
                    % (d["radius"], field, d["unit_ratio"]))
            per_unit = _NT_PER_UNIT.get(unit, 1.0) / d["unit_ratio"] if d["unit_ratio"] else math.inf
            best, best_err = None, 0.3
            for u in ("nT", "uT", "mG", "G"):
                err = abs(math.log10(_NT_PER_UNIT[u] / per_unit)) if per_unit > 0 else math.inf
                if err < best_err:
                    best, best_err = u, err
            if best and field_source not in ("given", "estimated"):
                text += "; the data look like %s (|h| about %s): pass --unit %s" % (best, "%.3g" % d["radius"], best)
            elif best:
                text += "; the data look like %s while the field is in %s: give the field in the data's unit" % (best, unit)
            x["message"] = text
            x["ratio"] = d["unit_ratio"]
        elif code == "sides_missing":
            x["message"] = "the field pointed through %d of the %d faces of the cube" % (d["sides_visited"], 2 * dim)
        elif code == "low_coverage":
            x["message"] = "the field visited %d of %d equal-area cells (%.0f%%)" % (
                d["cells_visited"], d["cells_total"], 100.0 * d["cell_fraction"])
        elif code == "weak_direction":
            x["message"] = ("the hard iron is determined to %.3g (1-sigma, Cramer-Rao) along the "
                            "least-excited direction, %.2g%% of the field" % (
                                d["weakest_sigma"], 100.0 * d["weakest_sigma"] / field))
        elif code == "residual_large":
            x["message"] = "RMS residual %.3g is %.2g%% of the field" % (
                d["residual_rms"], 100.0 * d["residual_rms"] / field)
        else:
            x["message"] = "acceptance check failed: " + code
        warnings.append(x)
    j["warnings"] = warnings
    return j


def result_to_cli_json(cal: Calibration, unit: str) -> Dict[str, Any]:
    """The JSON object `magcal fit` prints for this calibration (without the input's keys)."""
    r = cal.as_dict()
    j = _result_json(r)
    if r.get("model_choice") is not None:
        mc = r["model_choice"]
        if mc.get("criterion") == "evidence":
            j["model_choice"] = {
                "criterion": ("Laplace-approximated evidence of the MAP fits (physical prior); "
                              "a richer model needs a log Bayes factor above the margin"),
                "log_evidence": mc["log_evidence"],
                "model_weight": mc["model_weight"],
                "hard_iron_widened": bool(mc["hard_iron_widened"]),
                "candidates": mc["candidates"],
                "axis_vs_sphere": mc["axis_vs_sphere"],
                "full_vs_axis": mc["full_vs_axis"],
                "full_vs_sphere": mc["full_vs_sphere"],
            }
        else:
            j["model_choice"] = {
                "criterion": ("F tests on the refined (maximum-likelihood) costs: soft iron at 1% / sqrt(hard-iron variance ratio) with the shift test, scale factors at 5%"
                              if mc.get("refined") else
                              "F tests on the geometric residuals: soft iron at 1%, scale factors at 5%"),
                "candidates": mc["candidates"],
                "axis_vs_sphere": mc["axis_vs_sphere"],
                "full_vs_axis": mc["full_vs_axis"],
                "full_vs_sphere": mc["full_vs_sphere"],
            }
    if cal.ok and cal.diagnostics is not None:
        j["diagnostics"] = _diagnostics_json(cal.diagnostics, cal.dim, cal.field_strength,
                                             cal.field_source, unit)
    if cal.quality is not None:
        j["quality"] = cal.quality
    return j


def _short(v: Any) -> str:
    """apps/fit_json.cpp format_short(): %.3g."""
    return "%.3g" % v


def quality_messages(q: Dict[str, Any]) -> List[str]:
    """apps/fit_json.cpp quality_messages(): a line per failed gate, then the verdict."""
    def text(v: Any, unit: str) -> str:
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        s = _short(v) if number else "unknown"
        return s if (not unit or not number) else s + " " + unit
    out: List[str] = []
    for g in q["gates"]:
        if g["pass"]:
            continue
        line = (f"gate {g['name']} failed ({'hard' if g['hard'] else 'soft'}): "
                + text(g["value"], g["unit"]))
        if g["bound"] == "range":
            line += ", limits " + text(g["limit"][0], "") + " to " + text(g["limit"][1], g["unit"])
        else:
            line += (", at least " if g["bound"] == "min" else ", at most ") + text(g["limit"], g["unit"])
        out.append(line + "; " + g["meaning"])
    if out:
        out.append(f"quality: {q['verdict']} ({q['hard_failures']} hard, {q['soft_failures']} soft gate(s) failed)")
    return out


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _parse_location(text: str) -> Sequence[float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UsageError(f"--location must be LAT,LON,ALT_M (degrees, degrees, metres), got '{text}'")
    return values


def _plot(path: str, h: np.ndarray, cal: Calibration) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # an optional extra
        raise UsageError("--plot needs matplotlib (pip install 'pymagcal[plot]')") from e
    from .plotting import plot_calibration
    fig = plot_calibration(h, cal)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _auto_window(args: argparse.Namespace, h: np.ndarray, t: Optional[np.ndarray],
                 time_column: Optional[str], log: bool) -> Tuple[np.ndarray, Dict[str, Any]]:
    """``--window auto`` (the default with a time column), as magcal fit does it: the rows of
    the window segments.hpp finds, and the JSON's ``window`` object. ``t``: the times of the
    rows of ``h`` (None: no time column; ``time_column`` names it in messages); ``log``: a
    flight log (its times are seconds)."""
    asked = args.window == "auto"
    window_json: Dict[str, Any] = {"source": "all"}
    if t is None:
        if asked:
            raise UsageError("--window auto needs a time column (seconds): t or t_s")
        return h, window_json

    def fallback(why: str) -> Tuple[np.ndarray, Dict[str, Any]]:
        if asked and "increase" in why:
            raise UsageError("--window auto: " + why)
        print(f"magcal fit: warning: --window auto: {why}; all rows used", file=sys.stderr)
        window_json["auto_reason"] = why
        return h, window_json

    if len(h) < 2:
        return fallback("fewer than 2 rows")
    w = calibration_window(h, t, args.min_coverage)
    if w["status"] != "ok":
        why = w["reason"]
        # As magcal fit: a flight log's sparse readings are the logger's rate, not a unit.
        if log and ": are the times in seconds?" in why:
            why = why[:why.index(": are the times in seconds?")] + (
                ": the magnetometer was logged at a low rate (the log's times are seconds)")
        if "increase" in why and time_column is not None:
            why += f" (column '{time_column}')"
        return fallback(why)
    if w["end"] - w["begin"] < len(h):
        print(f"magcal fit: --window auto: fitting the {w['end'] - w['begin']} of {len(h)} rows with t in "
              f"[{w['t0']:.6g}, {w['t1']:.6g}] s (one distortion, the most motion; --window all for every row)",
              file=sys.stderr)
    segments = [{"t0": s["t0"], "t1": s["t1"], "samples": s["end"] - s["begin"],
                 "turn_deg": s["turn_deg"], "fit_ok": s["fit_ok"], "chosen": s["chosen"]}
                for s in w["segments"]]
    return h[w["begin"]:w["end"]], {"source": "auto", "t0": w["t0"], "t1": w["t1"],
                                    "samples": w["end"] - w["begin"], "segments": segments}


def _write_export(r: ExportResult, path: str) -> bool:
    try:
        with open(path, "w", encoding="utf-8", newline="") as f:
            f.write(r.text)
    except OSError:
        return False
    return True


def run_export(args: argparse.Namespace) -> int:
    """apps/cmd_export.cpp, run_export()."""
    if args.to not in FIRMWARES:
        raise UsageError(f"--to must be ardupilot, px4, px4-shell, betaflight, inav or ros2, not '{args.to}'")
    try:
        b, w, unit, field = read_calibration_file(args.calibration)
    except OSError as e:
        raise UsageError(f"cannot open calibration '{args.calibration}'") from e
    except CalibrationFileError as e:
        raise UsageError(str(e)) from e
    if args.units:
        if args.units not in UNITS:
            raise UsageError(f"unknown --units '{args.units}' (nT, uT, mG, G or T)")
        if unit and unit != args.units:
            print(f"magcal export: warning: --units {args.units} overrides the file's unit {unit}", file=sys.stderr)
        unit = args.units
    r = convert(b, w, unit, field, args.to, index=args.index, device_id=args.device_id,
                rotation=args.rotation, sys_id=args.sys_id, lsb_per_gauss=args.lsb_per_gauss,
                offsets_only=args.offsets_only, ros_node=args.node,
                rotation_tolerance_deg=args.rotation_tolerance, soft_iron_tolerance=args.soft_iron_tolerance,
                ardupilot_offs_max=args.offs_max)
    if not r.ok:
        print(f"magcal export: cannot export to {args.to}: {r.reason}", file=sys.stderr)
        return EXIT_CANNOT_CALIBRATE
    for warning in r.warnings:
        print(f"magcal export: warning: {warning}", file=sys.stderr)
    if not args.output:
        sys.stdout.write(r.text)
        return EXIT_OK
    if not _write_export(r, args.output):
        raise UsageError(f"cannot write '{args.output}'")
    return EXIT_OK


def export_fit(args: argparse.Namespace, j: Dict[str, Any], kind: str, meta: Dict[str, Any]) -> int:
    """apps/cmd_export.cpp, export_fit(): the Ok fit ``j`` as ``--export``'s parameters, a flight
    log's magnetometer in its own slot (ArduPilot compass I + 1, PX4 CAL_MAG<I> with the log's
    device id)."""
    index, device_id = None, None
    px4 = args.export in ("px4", "px4-shell")
    if args.export == "ardupilot" and kind in ("dataflash", "dataflash_text") and args.instance < 3:
        index = args.instance + 1
    if px4 and kind == "ulog" and args.instance < 4:
        index = args.instance
    if px4 and kind == "ulog" and meta.get("device_id"):
        device_id = int(meta["device_id"])
    unit = j["unit"] if isinstance(j.get("unit"), str) else ""
    field = j["field"] if isinstance(j.get("field"), (int, float)) else math.nan
    r = convert(np.asarray(j["hard_iron"]), np.asarray(j["correction"]), unit, field, args.export,
                index=index, device_id=device_id, lsb_per_gauss=args.lsb_per_gauss)
    if not r.ok:
        print(f"magcal fit: cannot export to {args.export}: {r.reason}", file=sys.stderr)
        return EXIT_CANNOT_CALIBRATE
    for warning in r.warnings:
        print(f"magcal fit: export warning: {warning}", file=sys.stderr)
    if not args.export_output:
        sys.stdout.write(r.text)
        return EXIT_OK
    if not _write_export(r, args.export_output):
        print(f"magcal fit: cannot write '{args.export_output}'", file=sys.stderr)
        return EXIT_USAGE
    print(f"magcal fit: {args.export} parameters written to {args.export_output}", file=sys.stderr)
    return EXIT_OK


def _read_ros(args: argparse.Namespace, kind: str, window: Optional[Tuple[float, float]]) -> Tuple[Any, ...]:
    """A ROS 1 or 2 bag (rosbags, pymagcal.readers; magcal fit does not read them): the rows in
    the window with finite readings, in the unit asked for, and the JSON's log object."""
    if args.when:
        raise UsageError("--when reads CSV columns and ULog or DataFlash fields, not ROS bags")
    if args.dim != 3:
        raise UsageError("a log gives a 3-axis magnetometer: use --dim 3")
    loaded = readers.read(args.file, instance=args.instance)
    unit = args.unit if args.unit_given else loaded.unit  # the log's own unit unless --unit
    h, t = loaded.mag * readers.unit_factor(loaded.unit, unit), loaded.t
    keep = np.ones(len(h), dtype=bool)
    if window is not None:
        keep &= (t >= window[0]) & (t <= window[1])
    in_window = int(keep.sum())
    finite = np.all(np.isfinite(h), axis=1)
    if args.strict and not np.all(finite[keep]):
        raise UsageError(f"{args.file}: non-finite value in the magnetometer samples (--strict)")
    skipped = int((keep & ~finite).sum())
    keep &= finite
    log_info = {"format": "ROS 2 bag" if kind == "ros2" else "ROS 1 bag",
                "source": loaded.source, "unit": loaded.unit, "samples": len(loaded.mag),
                "frame_id": loaded.meta.get("frame_id")}
    if unit != loaded.unit:
        log_info["converted_to"] = unit
    names = [f"m{a}_{unit}" for a in "xyz"]
    return h[keep], unit, t[keep], names, skipped, len(loaded.mag), in_window, log_info


def run_fit(args: argparse.Namespace) -> int:
    if args.export is None and (args.export_output is not None or args.lsb_per_gauss is not None):
        raise UsageError(("--export-output" if args.export_output is not None else "--lsb-per-gauss")
                         + " needs --export")
    if args.field is not None and not (math.isfinite(args.field) and args.field > 0):
        raise UsageError(f"--field must be a positive, finite field strength (got {args.field:.6f})")
    if not (0 <= args.min_coverage < 1):
        raise UsageError("--min-coverage must lie in [0, 1)")
    if args.location and args.field is not None:
        raise UsageError("--field and --location exclude each other")
    if bool(args.location) != bool(args.date):
        raise UsageError("--location and --date need each other")
    window = None
    if args.window and args.window not in ("auto", "all"):
        try:
            t0, t1 = (float(v) for v in args.window.split(","))
        except ValueError:
            t0 = t1 = math.nan
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 <= t1):
            raise UsageError(f"--window must be T0,T1 with finite T0 <= T1 (got '{args.window}')")
        window = (t0, t1)

    # The field columns: --columns, else found by their common names (as magcal fit does).
    names: Optional[List[str]] = [n.strip() for n in args.columns.split(",")] if args.columns else None
    if names is not None and len(names) != args.dim:
        raise UsageError(f"--columns must name {args.dim} columns for --dim {args.dim}")

    log_info: Optional[Dict[str, Any]] = None
    log_location: Optional[str] = None
    log_date: Optional[str] = None
    times: Optional[np.ndarray] = None
    time_column: Optional[str] = None
    try:
        kind = "csv" if args.file == "-" else readers.detect(args.file)
        if kind in ("ros1", "ros2"):
            h, unit, times, names, skipped, rows, in_window, log_info = _read_ros(args, kind, window)
            unit_known = True
        else:
            # CSV, ULog and DataFlash: magcal fit's own input (apps/log_input.cpp), its
            # messages and its warnings on stderr.
            d = _core.load_input(args.file, names or [], args.dim, window[0] if window else None,
                                 window[1] if window else None, args.strict, args.instance,
                                 args.unit if args.unit_given else "", args.when or "")
            if d["error"] is not None:
                raise UsageError(d["error"])
            kind = d["format"]
            h, names, named = d["values"], list(d["names"]), d["unit"]
            if named and args.unit_given and args.unit != named:
                raise UsageError(f"--unit {args.unit} but the columns' names say {named} ({names[0]})")
            unit = named or args.unit
            unit_known = bool(named) or args.unit_given
            skipped, rows, in_window = d["skipped"], d["rows"], d["in_window"]
            time_column = d["time_column"]
            times = d["t"] if time_column is not None else None
            log_info = json.loads(d["log"]) if d["log"] is not None else None
            log_location, log_date = d["location"], d["date"]
            if skipped:
                print(f"magcal fit: warning: skipped {skipped} row(s) with NaN or Inf in the field "
                      f"columns (first at line {d['first_skipped_line']})", file=sys.stderr)
    except readers.ReaderError as e:
        raise UsageError(str(e)) from e

    # A log's GPS position and date stand in for --location and --date (as magcal fit); its
    # failures are warnings and the field is estimated.
    location = _parse_location(args.location) if args.location else None
    date = args.date or None
    from_log = args.field is None and location is None and log_location is not None
    if from_log and not _core.HAVE_GEOMAG:
        if log_date is not None:
            print("magcal fit: warning: built without GeographicLib: the field at the log's GPS "
                  "position is not computed (it is estimated; --field gives it)", file=sys.stderr)
        from_log = False
    if from_log and log_date is None:
        print("magcal fit: warning: the log's GPS has a position but no UTC date: the field is "
              "estimated (give --location and --date for the model's)", file=sys.stderr)
        from_log = False
    if from_log:
        location, date = _parse_location(log_location), log_date
        try:
            reference_field(location[0], location[1], location[2], date, model=args.field_model)
        except (GeomagError, ValueError) as e:
            print(f"magcal fit: warning: the field at the log's GPS position ({log_location}, {log_date}): "
                  f"{e}; the field is estimated", file=sys.stderr)
            location = date = None
            from_log = False

    # The calibration window: given, every row, or (the default with a time column) found.
    if window is not None:
        window_json: Dict[str, Any] = {"source": "given", "t0": window[0], "t1": window[1],
                                       "samples": len(h)}
    elif args.window == "all":
        window_json = {"source": "all"}
    else:
        h, window_json = _auto_window(args, h, times, time_column, kind != "csv")

    try:
        cal = fit_samples(h, field=args.field,
                          location=location, date=date, model=args.model, field_model=args.field_model,
                          unit=unit if (unit_known and unit in _NT_PER_UNIT) else None,
                          min_coverage=args.min_coverage,
                          refine=not args.no_refine,
                          robust=None if args.robust == "none" else args.robust,
                          prior=None if args.prior == "none" else args.prior,
                          max_iterations=200,  # as magcal fit (refine.hpp's default)
                          threads=args.threads)
    except GeomagError as e:
        raise UsageError(str(e)) from e
    j = result_to_cli_json(cal, unit)
    if window is not None and in_window == 0:
        j["status"] = "too_few_samples"
        j["reason"] = "the window [%f, %f] selects no rows" % window
        j["reason_code"] = "empty_window"
    j["field_source"] = cal.field_source
    if cal.reference_field is not None:
        j["reference_field"] = dict(cal.reference_field)
        if from_log:
            j["reference_field"]["from_log"] = True
    j["unit"] = unit
    j["columns"] = names
    j["window"] = window_json
    j["skipped_rows"] = skipped
    j["rows"] = rows
    if log_info is not None:
        j["log"] = log_info
    text = json.dumps(j, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise UsageError(f"cannot write '{args.output}'") from e
    # --export without --export-output: the parameters on stdout, the JSON only in --output.
    exporting = args.export is not None
    if not exporting or args.export_output:
        sys.stdout.write(text)
    if args.plot:
        _plot(args.plot, h, cal)
    if not cal.ok and exporting:
        print("magcal fit: the fit is not Ok: nothing exported", file=sys.stderr)
    if not cal.ok:
        return EXIT_CANNOT_CALIBRATE
    # The failed gates, with their numbers, on stderr; a failed hard gate is exit 3 when strict
    # (as magcal fit --accept).
    q = j.get("quality")
    if q is None:
        return export_fit(args, j, kind, log_info or {}) if exporting else EXIT_OK
    for line in quality_messages(q):
        print("magcal fit: " + line, file=sys.stderr)
    if q["verdict"] == "reject" and args.accept == "strict":
        print("magcal fit: rejected: a hard acceptance gate failed (--accept warn to accept it anyway; "
              "the JSON's \"quality\" lists every gate)" + ("; nothing exported" if exporting else ""),
              file=sys.stderr)
        return EXIT_CANNOT_CALIBRATE
    return export_fit(args, j, kind, log_info or {}) if exporting else EXIT_OK


# Options whose value may start with '-' (a southern latitude, a western longitude, a window
# before zero), which argparse would otherwise take for an option.
_SIGNED_VALUES = ("--location", "--window")


def _join_signed_values(argv: Sequence[str]) -> List[str]:
    """``--location -35.3,149.1,588`` as ``--location=-35.3,149.1,588`` (magcal fit takes both)."""
    out: List[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if (a in _SIGNED_VALUES and i + 1 < len(argv) and len(argv[i + 1]) > 1
                and argv[i + 1][0] == "-" and (argv[i + 1][1].isdigit() or argv[i + 1][1] == ".")):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        if a == "--":
            out.extend(argv[i + 1:])
            break
        i += 1
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pymagcal",
                                description="Magnetometer calibration (magcal) from Python")
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fit", help="fit a calibration to a CSV or a PX4 ULog, ArduPilot .bin/.log, ROS 2 or ROS 1 bag")
    f.add_argument("file", help="CSV with a header line, .ulg, .bin, a text DataFlash .log, a rosbag2 "
                   "directory, .db3, .mcap or a ROS 1 .bag; '-': standard input (not a ROS bag)")
    f.add_argument("--dim", type=int, choices=(2, 3), default=3)
    f.add_argument("--model", choices=("sphere", "axis", "full", "auto"), default="auto")
    f.add_argument("--field", type=float, help="reference field strength in the data's unit")
    f.add_argument("--location", help="LAT,LON,ALT_M (WGS84 degrees, metres above the ellipsoid)")
    f.add_argument("--date", help="YYYY-MM-DD (UTC) of the reference field")
    f.add_argument("--field-model", choices=("igrf14", "wmm2025"), default="igrf14")
    f.add_argument("--unit", choices=("uT", "nT", "G", "mG", "T"), default=None,
                   help="unit of the data (CSV: default nT; a log: its own unit, converted if given)")
    f.add_argument("--columns", help="CSV field columns, e.g. mx,my,mz (default: found by their "
                   "common names, mx, mag_x, MagX, mx_uT, ..., the unit taken from a suffix)")
    f.add_argument("--window", help="T0,T1: rows whose time (CSV: t or t_s; logs: seconds) lies in [T0, T1]; "
                   "auto (the default with a time column): the longest stretch of motion over which the "
                   "distortion is constant (the JSON lists the segments); all: every row")
    f.add_argument("--instance", type=int, default=0, help="magnetometer instance in a log (default 0)")
    f.add_argument("--when", metavar="CONDITION",
                   help="fit only the rows where it holds, MSG.Field OP NUMBER joined by and / or, e.g. "
                        "'GPS.Spd > 3 and ATT.Roll < 30' (DataFlash), 'vehicle_gps_position.vel_m_s > 3' "
                        "(ULog) or a CSV column's name; before the window (as magcal fit --when)")
    f.add_argument("--output", help="also write the JSON result to this file")
    f.add_argument("--strict", action="store_true", help="refuse non-finite rows instead of skipping them")
    f.add_argument("--no-refine", action="store_true",
                   help="the plain two-step fit, without the maximum-likelihood refinement (no sigmas)")
    f.add_argument("--robust", choices=("auto", "none", "huber", "cauchy"), default="auto",
                   help="loss of the refinement: auto (the default: least squares, refitted with "
                        "cauchy when the residuals show spikes), none, huber or cauchy")
    f.add_argument("--accept", choices=("strict", "warn"), default="strict",
                   help="acceptance gates (docs/guide/quality.md): strict (the default) exits 3 when a "
                        "hard gate fails; warn prints the failed gates on stderr and exits 0")
    f.add_argument("--prior", choices=("physical", "none"), default="physical",
                   help="prior of the refinement: physical (the default; scale factors about 1, "
                        "sigma 0.1; hard iron sigma 2 field strengths) or none (maximum likelihood)")
    f.add_argument("--threads", type=_non_negative_int, default=0,
                   help="threads for the refinement's sums over the readings: 0 (the default) "
                        "every hardware thread, 1 none besides the main one")
    f.add_argument("--min-coverage", type=float, default=0.05)
    f.add_argument("--plot", help="draw the locus before and after and the visited cells to this PNG")
    f.add_argument("--export", choices=FIRMWARES, metavar="FIRMWARE",
                   help="also write the calibration as ardupilot, px4, px4-shell, betaflight, inav or ros2 "
                        "parameters (as the export command does), unless the fit is not Ok or the quality "
                        "gates reject it (--accept warn exports it anyway)")
    f.add_argument("--export-output", metavar="FILE",
                   help="FILE for --export's parameters (default: standard output, the JSON then only in --output)")
    f.add_argument("--lsb-per-gauss", type=float,
                   help="betaflight, inav (with --export): the sensor's counts per gauss")

    x = sub.add_parser("export", help="write a calibration (JSON from fit) as autopilot parameters")
    x.add_argument("calibration", metavar="CALIB", help="JSON written by fit")
    x.add_argument("--to", required=True, help="ardupilot (.parm), px4 (QGC .params), px4-shell (param set), "
                   "betaflight, inav (CLI set lines) or ros2 (parameter YAML)")
    x.add_argument("--index", type=int, default=-1,
                   help="compass slot: ardupilot 1-3 (default 1), px4 0-3 (default 0)")
    x.add_argument("--units", default="", help="the data's unit (nT, uT, mG, G, T); default: the file's 'unit'")
    x.add_argument("-o", "--output", default="", help="write to FILE instead of stdout")
    x.add_argument("--rotation-tolerance", type=float, default=0.1,
                   help="ardupilot, px4: largest rotation in W = R S (degrees) dropped to export S (default 0.1)")
    x.add_argument("--offs-max", type=float, default=1800.0, help="ardupilot: COMPASS_OFFS_MAX in mG (default 1800)")
    x.add_argument("--device-id", type=int, help="px4: write CAL_MAGn_ID")
    x.add_argument("--rotation", type=int, help="px4: write CAL_MAGn_ROT")
    x.add_argument("--sys-id", type=int, default=1,
                   help="px4: the vehicle's MAVLink system id in the .params file (default 1)")
    x.add_argument("--lsb-per-gauss", type=float, help="betaflight, inav: the sensor's counts per gauss")
    x.add_argument("--soft-iron-tolerance", type=float, default=0.01,
                   help="betaflight, inav: soft iron that may be dropped (default 0.01)")
    x.add_argument("--offsets-only", action="store_true", help="betaflight, inav: export the offsets, drop the matrix")
    x.add_argument("--node", default="/**", help="ros2: the node the parameters are for (default /**)")
    args = p.parse_args(_join_signed_values(sys.argv[1:] if argv is None else list(argv)))
    if args.command == "export":
        try:
            return run_export(args)
        except UsageError as e:
            print(f"magcal export: {e}", file=sys.stderr)
            return EXIT_USAGE
    args.unit_given = args.unit is not None
    if args.unit is None:
        args.unit = "nT"
    # Standard input ('-') is read by magcal fit's input code itself (the format from its first
    # bytes; named <stdin> in the messages).
    try:
        return run_fit(args)
    except UsageError as e:
        print(f"magcal fit: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
