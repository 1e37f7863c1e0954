"""``python -m pymagcal fit``: the JSON of ``magcal fit`` (compared with the C++ CLI when the
build gives its path in MAGCAL_CLI), exit codes, logs, --plot."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import pymagcal
from conftest import FIELD, TRUTHS, simulate


def run(*args, accept="warn"):
    """python -m pymagcal ARGS; `fit` with `--accept warn` unless `accept` says otherwise, as
    cli_args() gives the C++ CLI, so that the exit codes say whether a fit was made."""
    if args and args[0] == "fit" and accept is not None and "--accept" not in args:
        args = ("fit", "--accept", accept, *args[1:])
    p = subprocess.run([sys.executable, "-m", "pymagcal", *args], capture_output=True, text=True,
                       env=dict(os.environ))
    return p.returncode, p.stdout, p.stderr


def write_csv(path, h, extra_rows=()):
    with open(path, "w") as f:
        f.write("t,mx,my,mz\n")
        for i, row in enumerate(h):
            f.write(f"{0.01 * i!r},{float(row[0])!r},{float(row[1])!r},{float(row[2])!r}\n")
        for r in extra_rows:
            f.write(r + "\n")


def assert_same_json(a, b, path="$"):
    """Same keys, same strings, numbers equal to 1e-9 relative (the module and the CLI are
    compiled separately; the algebra is the same)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same_json(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: {a} != {b}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_json(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, (int, float)) and isinstance(b, (int, float)), f"{path}: {a!r} != {b!r}"
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def cli_args(args):
    """The C++ CLI's arguments for a comparison with pymagcal: `--accept warn`, as run() gives
    pymagcal (a failed hard gate makes both exit 3 by default: test_fit_gates_strict)."""
    assert args[0] == "fit"
    return ["fit", "--accept", "warn", *args[1:]]


@pytest.mark.parametrize("model", ["auto", "axis", "full", "sphere"])
def test_fit_csv_prints_the_cli_json(rng, tmp_path, model):
    a, b = TRUTHS["axis"]
    csv = tmp_path / "log.csv"
    write_csv(csv, simulate(rng, 800, a, b, FIELD, 0.05), ["8.0,nan,1,2"])
    args = ["fit", "--model", model, "--field", str(FIELD), str(csv)]
    code, out, err = run(*args)
    assert code == 0, err
    assert "skipped 1 row(s)" in err
    j = json.loads(out)
    assert j["status"] == "ok" and j["skipped_rows"] == 1 and j["rows"] == 801
    assert j["field_source"] == "given" and j["columns"] == ["mx", "my", "mz"]
    # (the sphere model cannot follow the axis truth's unequal scales: its offset is biased)
    np.testing.assert_allclose(j["hard_iron"], b, atol=0.3 if model == "sphere" else 0.05)
    assert "diagnostics" in j and j["diagnostics"]["cells_total"] == 72
    cli = os.environ.get("MAGCAL_CLI")
    if cli:
        p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
        assert p.returncode == code
        assert_same_json(json.loads(p.stdout), j)


def test_fit_gates_strict(rng, tmp_path):
    """The acceptance gates as magcal fit applies them: 30 readings for the axis model's 6
    parameters fail samples_per_parameter (a hard gate): exit 3 by default, every failed gate
    named on stderr with its numbers, the same JSON and lines from both CLIs; --accept warn 0."""
    a, b = TRUTHS["axis"]
    csv = tmp_path / "short.csv"
    write_csv(csv, simulate(rng, 30, a, b, FIELD, 0.05))
    args = ["fit", "--model", "axis", "--field", str(FIELD), str(csv)]
    code, out, err = run(*args, accept=None)
    assert code == 3, err
    j = json.loads(out)
    assert j["status"] == "ok" and j["quality"]["verdict"] == "reject"
    gate = {g["name"]: g for g in j["quality"]["gates"]}["samples_per_parameter"]
    assert not gate["pass"] and gate["hard"] and gate["value"] == 5 and gate["limit"] == 10
    assert "gate samples_per_parameter failed (hard): 5 samples, at least 10 samples" in err
    assert "rejected: a hard acceptance gate failed" in err
    code, _, err_warn = run(*args, accept="warn")
    assert code == 0 and "rejected" not in err_warn
    cli = os.environ.get("MAGCAL_CLI")
    if cli:
        p = subprocess.run([cli, *args], capture_output=True, text=True)
        assert p.returncode == 3
        assert_same_json(json.loads(p.stdout), j)
        assert p.stderr.splitlines() == err.splitlines()


def test_fit_refusal_and_usage_exit_codes(rng, tmp_path):
    csv = tmp_path / "flat.csv"
    u = rng.standard_normal((300, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    write_csv(csv, np.column_stack([40 * u, np.full(300, 3.0)]))
    code, out, _ = run("fit", "--model", "axis", str(csv))
    assert code == 3
    j = json.loads(out)
    assert j["status"] == "degenerate" and j["hard_iron"] is None
    cli = os.environ.get("MAGCAL_CLI")
    if cli:
        p = subprocess.run([cli, *cli_args(["fit", "--model", "axis", str(csv)])], capture_output=True, text=True)
        assert p.returncode == 3
        assert_same_json(json.loads(p.stdout), j)
    code, _, err = run("fit", "--field", "-1", str(csv))
    assert code == 2 and "--field must be a positive" in err
    code, _, err = run("fit", str(tmp_path / "missing.csv"))
    assert code == 2 and "cannot open" in err
    code, _, err = run("fit", "--columns", "a,b,c", str(csv))
    assert code == 2 and "no column named 'a'" in err


def test_plot_writes_a_png(rng, tmp_path):
    pytest.importorskip("matplotlib", reason="matplotlib not installed (pymagcal[plot])")
    a, b = TRUTHS["full"]
    csv = tmp_path / "log.csv"
    write_csv(csv, simulate(rng, 600, a, b, FIELD, 0.05))
    png = tmp_path / "fit.png"
    code, _, err = run("fit", "--plot", str(png), str(csv))
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_python_api_matches_cli_json_builder(rng):
    from pymagcal.cli import result_to_cli_json
    a, b = TRUTHS["axis"]
    cal = pymagcal.fit(simulate(rng, 800, a, b, FIELD, 0.05), field=FIELD)
    j = result_to_cli_json(cal, "nT")
    assert j["model"] == cal.model and j["hard_iron"] == list(map(float, cal.hard_iron))
    # The default: MAP candidates chosen by their evidence (auto_fit.hpp), as magcal fit.
    assert j["model_choice"]["criterion"].startswith("Laplace-approximated evidence")
    assert abs(sum(j["model_choice"]["model_weight"].values()) - 1.0) < 1e-12
    assert j["prior"] is True and 0.0 <= j["prior_share"] < 0.5
    ml = result_to_cli_json(pymagcal.fit(simulate(rng, 800, a, b, FIELD, 0.05), field=FIELD,
                                         prior=None), "nT")
    assert ml["model_choice"]["criterion"].startswith("F test") and ml["prior"] is False


def test_fit_reads_standard_input(rng, tmp_path):
    # '-' reads standard input (a CSV here; a log's format is told by its first bytes), as
    # magcal fit does, with the same result as the file.
    a, b = TRUTHS["axis"]
    csv = tmp_path / "log.csv"
    write_csv(csv, simulate(rng, 500, a, b, FIELD, 0.05))
    code, out, err = run("fit", "--model", "axis", "--field", str(FIELD), str(csv))
    assert code == 0, err
    with open(csv, "rb") as f:
        p = subprocess.run([sys.executable, "-m", "pymagcal", "fit", "--model", "axis", "--field",
                            str(FIELD), "-"], stdin=f, capture_output=True, text=True,
                           env=dict(os.environ))
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["hard_iron"] == json.loads(out)["hard_iron"]
    empty = subprocess.run([sys.executable, "-m", "pymagcal", "fit", "-"], stdin=subprocess.DEVNULL,
                           capture_output=True, text=True, env=dict(os.environ))
    assert empty.returncode == 2 and "<stdin>" in empty.stderr and "empty" in empty.stderr


def magnet_log(path, time=True):
    """t_s, mx, my, mz (uT, 100 rows/s): 15 s at rest, a magnet attached (0.5 s), 3.5 s at rest
    and 30 s of motion with it, removed during the motion (0.5 s), 10 s of motion without it."""
    rng = np.random.default_rng(21)
    t = 0.01 * np.arange(5950)
    moving = t >= 19.0
    steps = np.cumsum(moving)
    a, b = 0.3 + 0.02 * steps, 1.1 + 0.0074 * steps
    u = np.column_stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)])
    s = np.interp(t, [0, 15.0, 15.5, 49.0, 49.5, 60], [0, 0, 1, 1, 0, 0])
    board, magnet = np.array([1.0, -2.0, 0.5]), np.array([18.0, -9.0, 12.0])
    h = 50.0 * u + (1 - s)[:, None] * board + s[:, None] * magnet + rng.normal(0, 0.3, (len(t), 3))
    with open(path, "w") as f:
        f.write("t_s,mx,my,mz\n" if time else "mx,my,mz\n")
        for ti, row in zip(t, h):
            f.write((f"{float(ti)!r}," if time else "") + ",".join(repr(float(v)) for v in row) + "\n")
    return t, h


def test_calibration_window_finds_the_magnet_span(tmp_path):
    t, h = magnet_log(tmp_path / "m.csv")
    w = pymagcal.calibration_window(h, t)
    assert w["status"] == "ok", w["reason"]
    # (the removal ends at 49.5 s; a block whose shift lies across the field is not seen)
    assert 15.5 <= w["t0"] <= 16.0 and 48.5 <= w["t1"] <= 49.5
    assert w["segments"][0]["begin"] == 0 and w["segments"][-1]["end"] == len(t)
    bad = pymagcal.calibration_window(h, t[::-1].copy())
    assert bad["status"] == "degenerate" and "increase" in bad["reason"]
    with pytest.raises(ValueError):
        pymagcal.calibration_window(h, t[:10])


@pytest.mark.parametrize("window", [None, "auto", "all", "20,40"])
def test_fit_window_matches_the_cli(tmp_path, window):
    csv = tmp_path / "m.csv"
    magnet_log(csv)
    args = ["fit", "--field", "50", *(["--window", window] if window else []), str(csv)]
    code, out, err = run(*args)
    assert code == 0, err
    j = json.loads(out)
    assert j["window"]["source"] == {None: "auto", "auto": "auto", "all": "all", "20,40": "given"}[window]
    if j["window"]["source"] == "auto":
        np.testing.assert_allclose(j["hard_iron"], [18.0, -9.0, 12.0], atol=0.2)
    cli = os.environ.get("MAGCAL_CLI")
    if cli:
        p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
        assert p.returncode == code
        assert_same_json(json.loads(p.stdout), j)


def test_fit_window_auto_needs_time(tmp_path):
    csv = tmp_path / "untimed.csv"
    magnet_log(csv, time=False)
    code, out, err = run("fit", str(csv))
    assert code == 0 and json.loads(out)["window"] == {"source": "all"}
    code, _, err = run("fit", "--window", "auto", str(csv))
    assert code == 2 and "needs a time column" in err


# ---- export, and fit --export: the same bytes as magcal's (the conversion is the C++ one) -----

def run_here(*args):
    """pymagcal.cli.main(ARGS) in this process (what python -m pymagcal runs, without the
    interpreter's start-up per case): exit code, stdout, stderr."""
    import contextlib
    import io
    from pymagcal import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return code, out.getvalue(), err.getvalue()


def run_cli(cli, *args):
    p = subprocess.run([cli, *args], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def calibration_files(tmp_path):
    """Calibrations as magcal fit writes them (uT): symmetric soft iron, diagonal, an offset of
    1900 mG, a correction holding a 5-degree rotation, a failed fit."""
    def write(name, b, w, **extra):
        j = {"status": "ok", "model": "full", "dim": 3, "hard_iron": b, "correction": w, "unit": "uT",
             "field": 50.0, "columns": ["mx", "my", "mz"]}
        j.update(extra)
        path = tmp_path / name
        path.write_text(json.dumps(j, indent=2))
        return str(path)
    w = [[1.05, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]]
    c, s = math.cos(math.radians(5.0)), math.sin(math.radians(5.0))
    rotated = (np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array(w)).tolist()
    return {
        "sym": write("sym.json", [12.5, -33.0, 41.2], w),
        "diag": write("diag.json", [12.5, -33.0, 41.2], [[1.05, 0, 0], [0, 0.97, 0], [0, 0, 1.01]], model="axis"),
        "far": write("far.json", [12.5, -190.0, 41.2], w),
        "rotated": write("rotated.json", [12.5, -33.0, 41.2], rotated, model="aligned"),
        "failed": write("failed.json", [0, 0, 0], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], status="degenerate"),
    }


EXPORT_CASES = [
    # (calibration, arguments, exit code)
    ("sym", ["--to", "ardupilot"], 0),
    ("sym", ["--to", "ardupilot", "--index", "2", "--units", "mG"], 0),  # two warnings
    ("sym", ["--to", "px4", "--index", "1", "--device-id", "396809", "--rotation", "0", "--sys-id", "3"], 0),
    ("sym", ["--to", "px4-shell"], 0),
    ("sym", ["--to", "betaflight", "--lsb-per-gauss", "1090", "--offsets-only"], 0),
    ("diag", ["--to", "inav", "--lsb-per-gauss", "1090"], 0),
    ("sym", ["--to", "ros2", "--node", "/mag_corrector"], 0),
    ("far", ["--to", "px4"], 0),  # a warning: beyond 1.3 G
    ("rotated", ["--to", "ardupilot", "--rotation-tolerance", "6"], 0),  # dropped, with a warning
    # Refused: the reason on stderr, exit 3.
    ("far", ["--to", "ardupilot"], 3),
    ("rotated", ["--to", "ardupilot"], 3),
    ("rotated", ["--to", "px4"], 3),
    ("sym", ["--to", "betaflight"], 3),
    ("sym", ["--to", "inav", "--lsb-per-gauss", "1090"], 3),
    # Usage errors, exit 2.
    ("sym", ["--to", "apm"], 2),
    ("sym", ["--to", "px4", "--units", "gauss"], 2),
    ("failed", ["--to", "ardupilot"], 2),
    ("missing", ["--to", "ardupilot"], 2),
]


@pytest.fixture
def magcal_cli():
    cli = os.environ.get("MAGCAL_CLI")
    if not cli:
        pytest.skip("MAGCAL_CLI (the C++ CLI to compare with) not set")
    return cli


def test_export_matches_magcal_export(tmp_path, magcal_cli):
    """python -m pymagcal export against magcal export: stdout, stderr and exit code, byte for
    byte, for every firmware, the warnings, the refusals and the usage errors."""
    files = calibration_files(tmp_path)
    files["missing"] = str(tmp_path / "missing.json")
    for name, args, want in EXPORT_CASES:
        argv = ["export", files[name], *args]
        expected = run_cli(magcal_cli, *argv)
        assert expected[0] == want, (argv, expected)
        assert run_here(*argv) == expected, argv
    # -o FILE: the same file, nothing on stdout.
    out = tmp_path / "mag.params"
    argv = ["export", files["sym"], "--to", "px4", "-o", str(out)]
    assert run_cli(magcal_cli, *argv) == (0, "", "")
    written = out.read_bytes()
    out.unlink()
    assert run_here(*argv) == (0, "", "")
    assert out.read_bytes() == written and written.startswith(b"# Onboard parameters for Vehicle 1\n")
    bad = ["export", files["sym"], "--to", "ardupilot", "-o", str(tmp_path / "no" / "such.parm")]
    assert run_here(*bad) == run_cli(magcal_cli, *bad)
    # And once through the interpreter's entry point.
    argv = ["export", files["far"], "--to", "ardupilot"]
    assert run("export", *argv[1:]) == run_cli(magcal_cli, *argv)


def test_fit_export_matches_magcal_fit_export(rng, tmp_path, magcal_cli):
    """fit --export against magcal fit --export: the parameters on stdout (the JSON then only
    in --output), or in --export-output; the refusal; nothing exported when the gates reject."""
    a, b = TRUTHS["full"]
    csv = tmp_path / "log.csv"
    h = simulate(rng, 800, a, b, FIELD, 0.05)
    with open(csv, "w") as f:
        f.write("mx_uT,my_uT,mz_uT\n")
        for row in h:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    base = ["fit", "--accept", "warn", "--model", "full", "--field", str(FIELD), "--window", "all"]
    argv = [*base, "--export", "ardupilot", str(csv)]
    expected = run_cli(magcal_cli, *argv)
    assert expected[0] == 0 and expected[1].startswith("# magcal export: ArduPilot compass 1"), expected
    assert run_here(*argv) == expected

    js, params = tmp_path / "fit.json", tmp_path / "mag.params"
    argv = [*base, "--output", str(js), "--export", "px4", "--export-output", str(params), str(csv)]
    code, out, err = run_cli(magcal_cli, *argv)
    assert code == 0 and err.endswith(f"magcal fit: px4 parameters written to {params}\n"), err
    cpp_params, cpp_json = params.read_bytes(), json.loads(js.read_text())
    assert json.loads(out) == cpp_json
    params.unlink()
    code_py, out_py, err_py = run_here(*argv)
    assert (code_py, err_py) == (code, err)
    assert params.read_bytes() == cpp_params
    assert_same_json(json.loads(out_py), cpp_json)
    # The fitted JSON exported by the export command: the same text as fit --export wrote.
    assert run_here("export", str(js), "--to", "px4")[1].encode() == cpp_params

    argv = [*base, "--export", "betaflight", str(csv)]  # no --lsb-per-gauss: refused
    expected = run_cli(magcal_cli, *argv)
    assert expected[0] == 3 and "cannot export to betaflight" in expected[2]
    assert run_here(*argv) == expected

    short = tmp_path / "short.csv"
    with open(short, "w") as f:
        f.write("mx_uT,my_uT,mz_uT\n")
        for row in h[:30]:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    argv = ["fit", "--model", "axis", "--field", str(FIELD), "--window", "all", "--export", "ardupilot", str(short)]
    expected = run_cli(magcal_cli, *argv)
    assert expected[0] == 3 and expected[1] == "" and expected[2].endswith("; nothing exported\n"), expected
    assert run_here(*argv) == expected


def test_fit_logs_print_the_cli_json(rng, tmp_path):
    # A ULog with a GPS fix south of the equator (the field then comes from the log's position
    # and date, as in magcal fit) and a DataFlash log with the vehicle's calibration to undo:
    # the same JSON from both tools, the same warnings.
    from test_readers import SENSOR_MAG, ulog_bytes, write_dataflash
    import struct
    lat, lon, alt = -35.3632621, 149.1652374, 584.0
    strength_g = pymagcal.field(lat, lon, alt, "2026-07-01")["total"] * 1e-5
    a, b = TRUTHS["axis"]
    h = simulate(rng, 900, a, b * 0.01 * strength_g / 0.5, strength_g, 0.0005 * strength_g / 0.5)
    gps = (b"vehicle_gps_position:uint64_t timestamp;uint64_t time_utc_usec;int32_t lat;int32_t lon;"
           b"int32_t alt;uint8_t fix_type;")
    utc_us = 1782864000 * 10**6  # 2026-07-01T00:00:00Z
    rows = [(1, struct.pack("<QQiiiB", 500_000 + 200_000 * k, utc_us + 200_000 * k, round(lat * 1e7),
                            round(lon * 1e7), round(alt * 1e3), 3)) for k in range(10)]
    rows += [(0, struct.pack("<QI3f", 1_000_000 + 20_000 * k, 7, *map(float, v))) for k, v in enumerate(h)]
    ulg = tmp_path / "south.ulg"
    ulg.write_bytes(ulog_bytes([SENSOR_MAG, gps], {0: (0, b"sensor_mag"), 1: (0, b"vehicle_gps_position")}, rows))
    raw = simulate(rng, 700, a, b * 10, 500.0, 0.5)
    bin_path = tmp_path / "vehicle.BIN"
    write_dataflash(bin_path, np.round(raw + (10, -20, 30)), (10, -20, 30), (0, 0, 0), {"COMPASS_SCALE": 1.0})
    cases = [(["fit", "--model", "axis", "--window", "all", str(ulg)], "igrf14"),
             (["fit", "--unit", "uT", "--model", "axis", str(ulg)], "igrf14"),
             (["fit", "--field", "500", "--model", "full", str(bin_path)], "given")]
    cli = os.environ.get("MAGCAL_CLI")
    for args, source in cases:
        code, out, err = run(*args)
        assert code == 0, err
        j = json.loads(out)
        assert j["status"] == "ok" and j["field_source"] == source, j
        if source == "igrf14":
            assert j["reference_field"]["from_log"] is True
            assert j["log"]["position"]["date"] == "2026-07-01" and j["log"]["position"]["fixes"] == 10
            np.testing.assert_allclose(j["log"]["position"]["latitude"], lat, atol=1e-7)
        else:
            assert j["log"]["calibration_undone"] == 700 and j["log"]["format"] == "DataFlash"
        if cli:
            p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
            assert p.returncode == code, p.stderr
            assert_same_json(json.loads(p.stdout), j)
            assert [x for x in p.stderr.splitlines() if "warning" in x] == \
                   [x for x in err.splitlines() if "warning" in x]


def test_fit_takes_southern_and_western_coordinates(rng, tmp_path):
    # argparse alone would take "-35.36,..." for an option; magcal fit takes it as the value.
    a, b = TRUTHS["axis"]
    csv = tmp_path / "log.csv"
    write_csv(csv, simulate(rng, 600, a, b, FIELD, 0.05))
    for args in (["fit", "--location", "-35.36,149.17,588", "--date", "2026-07-01", "--unit", "uT", str(csv)],
                 ["fit", "--location=-35.36,-49.17,588", "--date", "2026-07-01", "--unit", "uT", str(csv)]):
        code, out, err = run(*args)
        assert code == 0, err
        j = json.loads(out)
        assert j["field_source"] == "igrf14" and j["reference_field"]["latitude"] == -35.36
        cli = os.environ.get("MAGCAL_CLI")
        if cli:
            p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
            assert p.returncode == 0, p.stderr
            assert_same_json(json.loads(p.stdout), j)
    code, _, err = run("fit", "--window", "-5,20", "--field", str(FIELD), str(csv))
    assert code == 0, err


def test_fit_log_from_standard_input(rng, tmp_path):
    # Any log the readers take comes through a pipe: a text DataFlash log here.
    from test_readers import df_text
    m0 = np.round(simulate(rng, 400, *TRUTHS["axis"], 500.0, 0.5))
    text = df_text([m0, m0], names=("MAG", "MAG2"))
    p = subprocess.run([sys.executable, "-m", "pymagcal", "fit", "--accept", "warn", "--field", "500",
                        "--model", "axis", "--window", "all", "-"], input=text.encode(),
                       capture_output=True, env=dict(os.environ))
    assert p.returncode == 0, p.stderr
    j = json.loads(p.stdout)
    assert j["log"]["format"] == "DataFlash text" and j["log"]["samples"] == 400


def test_fit_when_matches_the_cli(rng, tmp_path):
    # --when: the same rows kept (a CSV column, a DataFlash field, a ULog field), the same count
    # on stderr, the same refusals, from both tools.
    from test_readers import SENSOR_MAG, ulog_bytes, write_dataflash
    import struct
    a, b = TRUTHS["axis"]
    csv = tmp_path / "log.csv"
    write_csv(csv, simulate(rng, 900, a, b, FIELD, 0.05))
    bin_path = tmp_path / "v.BIN"
    raw = simulate(rng, 800, a, b * 10, 500.0, 0.5)
    write_dataflash(bin_path, np.round(raw), (0, 0, 0), (0, 0, 0), {})
    h = simulate(rng, 700, a, b * 0.01, 0.5, 0.0005)
    ulg = tmp_path / "f.ulg"
    ulg.write_bytes(ulog_bytes([SENSOR_MAG], {0: (0, b"sensor_mag")},
                               [(0, struct.pack("<QI3f", 1_000_000 + 20_000 * k, 0, *map(float, v)))
                                for k, v in enumerate(h)]))
    ok_cases = [["fit", "--field", str(FIELD), "--when", "t < 6 or t >= 7.5", str(csv)],
                ["fit", "--field", "500", "--model", "axis", "--when", "MAG.TimeUS >= 2e6", str(bin_path)],
                ["fit", "--field", "0.5", "--when", "(sensor_mag.x > -1) and sensor_mag.timestamp < 1.2e7",
                 str(ulg)]]
    bad_cases = [["fit", "--field", str(FIELD), "--when", "t > 1e9", str(csv)],
                 ["fit", "--field", "500", "--when", "GPS.Spd > 3", str(bin_path)],
                 ["fit", "--field", "0.5", "--when", "sensor_mag.nope > 3", str(ulg)],
                 ["fit", "--field", "0.5", "--when", "x >> 3", str(csv)]]
    cli = os.environ.get("MAGCAL_CLI")
    for args in ok_cases + bad_cases:
        code, out, err = run(*args)
        if args in ok_cases:
            assert code == 0, err
            j = json.loads(out)
            assert 0 < j["log"]["when"]["kept"] < j["log"]["when"]["of"], j["log"]
            assert f"keeps {j['log']['when']['kept']} of" in err
        else:
            assert code == 2 and "--when" in err, (args, code, err)
        if cli:
            p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
            assert p.returncode == code, p.stderr
            if code == 0:
                assert_same_json(json.loads(p.stdout), json.loads(out))
            else:
                assert p.stderr == err


def test_fit_sparse_log_names_the_rate_not_the_unit(rng, tmp_path):
    # A ULog whose magnetometer is logged at 2 Hz: too sparse for the window search's 2-s
    # windows. Its times are seconds, so neither tool asks whether they are.
    from test_readers import SENSOR_MAG, ulog_bytes
    import struct
    h = simulate(rng, 200, *TRUTHS["axis"], 0.5, 0.0005)
    ulg = tmp_path / "sparse.ulg"
    ulg.write_bytes(ulog_bytes([SENSOR_MAG], {0: (0, b"sensor_mag")},
                               [(0, struct.pack("<QI3f", 1_000_000 + 500_000 * k, 0, *map(float, v)))
                                for k, v in enumerate(h)]))
    args = ["fit", "--field", "0.5", "--model", "axis", str(ulg)]
    code, out, err = run(*args)
    assert code == 0, err
    assert "logged at a low rate" in err and "are the times in seconds" not in err
    assert json.loads(out)["window"]["source"] == "all"
    cli = os.environ.get("MAGCAL_CLI")
    if cli:
        p = subprocess.run([cli, *cli_args(args)], capture_output=True, text=True)
        assert p.returncode == 0 and p.stderr == err, p.stderr
        assert_same_json(json.loads(p.stdout), json.loads(out))
