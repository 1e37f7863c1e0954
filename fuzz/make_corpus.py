#!/usr/bin/env python3
"""Writes magcal's seed corpus under fuzz/corpus/<target>/ (committed; rerun to regenerate).

Estimator seeds follow fuzz_input.hpp's layout: byte 0 the configuration, byte 1 the scale
exponent + 128, then the readings. Each configuration (float/double x 2-D/3-D x field given or
not x raw/int16 encoding) gets a distorted sphere or circle that calibrates, and a few that
must not (planar, identical, too few, a NaN). The CSV seeds are small logs, good and bad.
"""
import argparse
import json
import math
import os
import random
import struct
import subprocess
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def points(dim, n, rng, kind="good"):
    b = [0.2, -0.1, 0.05][:dim]
    a = [1.1, 0.9, 1.03][:dim]
    out = []
    for k in range(n):
        if kind == "identical":
            u = [0.3, 0.4, 0.5][:dim]
        elif kind == "planar" and dim == 3:
            t = 2 * math.pi * k / n
            u = [0.6 * math.cos(t), 0.6 * math.sin(t), 0.8]
        else:
            while True:
                u = [rng.uniform(-1, 1) for _ in range(dim)]
                r = math.sqrt(sum(x * x for x in u))
                if 0.1 < r <= 1:
                    break
            u = [x / r for x in u]
        out.append([a[i] * u[i] + b[i] + rng.gauss(0, 0.002) for i in range(dim)])
    return out


def encode(cfg_double, dim, field, encoding, option, pts, nan=False):
    b0 = (1 if cfg_double else 0) | (2 if dim == 3 else 0) | (4 if field else 0)
    b0 |= (encoding & 3) << 3 | (option & 7) << 5
    body = bytearray()
    if encoding == 0:
        fmt = "<d" if cfg_double else "<f"
        for p in pts:
            for x in p:
                body += struct.pack(fmt, x)
        if nan and pts:
            body[0:struct.calcsize(fmt)] = struct.pack(fmt, float("nan"))
        return bytes([b0, 128]) + bytes(body)
    for p in pts:
        for x in p:
            body += struct.pack("<h", max(-32768, min(32767, int(round(x * 16384)))))
    return bytes([b0, 128 - 14]) + bytes(body)


def write(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def estimator_seeds():
    rng = random.Random(20250)
    for target in ("fuzz_two_step", "fuzz_accumulator", "fuzz_ekf"):
        for dbl in (False, True):
            for dim in (2, 3):
                for field in (False, True):
                    for enc in (0, 1):
                        tag = f"{'d' if dbl else 'f'}{dim}{'r' if field else 'e'}{enc}"
                        write(target, f"good_{tag}", encode(dbl, dim, field, enc, 0, points(dim, 40, rng)))
                write(target, f"planar_{'d' if dbl else 'f'}{dim}",
                      encode(dbl, dim, True, 0, 0, points(dim, 30, rng, "planar")))
                write(target, f"identical_{'d' if dbl else 'f'}{dim}",
                      encode(dbl, dim, True, 1, 0, points(dim, 20, rng, "identical")))
                write(target, f"few_{'d' if dbl else 'f'}{dim}",
                      encode(dbl, dim, False, 0, 0, points(dim, 2 * dim - 1, rng)))
                write(target, f"nan_{'d' if dbl else 'f'}{dim}",
                      encode(dbl, dim, True, 0, 3, points(dim, 30, rng), nan=True))


def csv_seeds():
    rng = random.Random(7)
    good = "t,mx,my,mz,temp\n" + "".join(
        f"{0.1 * k:.1f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},21.5\n" for k, p in enumerate(points(3, 30, rng)))
    seeds = {
        "good.csv": good,
        "crlf.csv": good.replace("\n", "\r\n"),
        "bom.csv": "\ufeff" + good,
        "nan.csv": "mx,my,mz\n1,2,3\nnan,inf,-inf\n1e300,-1e-320,0x1p3\n",
        "ragged.csv": "mx,my,mz\n1,2,3\n4,5\n",
        "blank.csv": "\n \n\t\nmx , my\t,mz\n\n1 , 2 , 3 \n",
        "text.csv": "mx,my,mz\n1,two,3\n",
        "dup.csv": "mx,mx\n1,2\n",
        "header.csv": "mx,my,mz",
        "empty.csv": "",
    }
    for name, text in seeds.items():
        write("fuzz_csv", name, text.encode("utf-8"))


def calibration_seeds():
    i3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    i2 = [[1, 0], [0, 1]]

    def cal(n=3, **keys):
        j = {"status": "ok", "dim": n, "hard_iron": [12.5, -7.25, 4.0][:n],
             "correction": i3 if n == 3 else i2, "columns": ["mx", "my", "mz"][:n]}
        j.update(keys)
        return json.dumps({k: v for k, v in j.items() if v is not None}, indent=1)

    full3 = [[1.02, 0.013, -0.004], [0.013, 0.97, 0.008], [-0.004, 0.008, 1.01]]
    rot = [[0.995, -0.0998, 0.0], [0.0998, 0.995, 0.0], [0.0, 0.0, 1.0]]
    aligned = [[sum(rot[i][k] * full3[k][c] for k in range(3)) for c in range(3)] for i in range(3)]
    seeds = {
        "sphere2.json": cal(2, model="sphere", correction=[[1.1, 0], [0, 1.1]], field=20.0),
        "sphere3.json": cal(3, model="sphere", correction=[[0.9, 0, 0], [0, 0.9, 0], [0, 0, 0.9]], field=50.0),
        "axis2.json": cal(2, model="axis", correction=[[1.1, 0], [0, 0.93]]),
        "axis3.json": cal(3, model="axis", correction=[[1.1, 0, 0], [0, 0.93, 0], [0, 0, 1.04]]),
        "full2.json": cal(2, model="full", correction=[[1.1, 0.02], [0.02, 0.93]]),
        "full3.json": cal(3, model="full", correction=full3, field=48500.0),
        "aligned3.json": cal(3, model="aligned", correction=aligned),
        "nomodel.json": cal(3, dim=None, status=None, columns=None, correction=full3),
        "dim_vs_hard_iron.json": cal(3, dim=2),
        "dim_vs_correction.json": cal(3, correction=i2),
        "dim_string.json": cal(3, dim="3"),
        "ragged.json": cal(3, correction=[[1, 0, 0], [0, 1], [0, 0, 1]]),
        "reflection.json": cal(3, correction=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
        "singular.json": cal(3, correction=[[1, 2, 3], [2, 4, 6], [0, 0, 1]]),
        "sphere_not_scalar.json": cal(3, model="sphere", correction=[[1, 0, 0], [0, 1.1, 0], [0, 0, 1]]),
        "axis_not_diagonal.json": cal(3, model="axis", correction=full3),
        "full_not_symmetric.json": cal(3, model="full", correction=aligned),
        "full_not_definite.json": cal(3, model="full", correction=[[-1, 0, 0], [0, -1, 0], [0, 0, 1]]),
        "aligned2.json": cal(2, model="aligned"),
        "unknown_model.json": cal(3, model="ellipsoid"),
        "field_zero.json": cal(3, field=0),
        "columns_two.json": cal(3, columns=["mx", "my"]),
        "columns_twice.json": cal(3, columns=["mx", "mx", "mz"]),
        "status_failed.json": cal(3, status="degenerate", hard_iron=None, correction=None),
        "duplicate.json": '{"hard_iron": [0, 0, 0], "correction": [[1,0,0],[0,1,0],[0,0,1]], "hard_iron": [1, 2, 3]}',
        "huge.json": cal(3, hard_iron=[1e300, -1e300, 0], correction=[[1e-300, 0, 0], [0, 1e300, 0], [0, 0, 1]]),
        "truncated.json": cal(3)[:40],
        "empty.json": "",
    }
    for name, text in seeds.items():
        write("fuzz_calibration", name, text.encode("utf-8"))


def fit_seeds(magcal):
    """What `magcal fit` writes: each model and dimension, and aligned with --accel."""
    rng = random.Random(32)
    with tempfile.TemporaryDirectory() as tmp:
        def log(name, header, rows):
            path = os.path.join(tmp, name)
            with open(path, "w") as f:
                f.write(header + "\n" + "".join(",".join(f"{x:.6f}" for x in r) + "\n" for r in rows))
            return path

        def fit(name, args, path):
            out = subprocess.run([magcal, "fit", "--field", "1.0"] + args + [path], check=True,
                                 capture_output=True, text=True).stdout
            write("fuzz_calibration", name, out.encode("utf-8"))

        log2 = log("log2.csv", "mx,my", points(2, 120, rng))
        log3 = log("log3.csv", "mx,my,mz", points(3, 200, rng))
        for model in ("sphere", "axis", "full"):
            fit(f"fit_{model}2.json", ["--dim", "2", "--model", model], log2)
            fit(f"fit_{model}3.json", ["--model", model], log3)
        # At rest in random attitudes, the magnetometer's axes 5 degrees about z off the
        # accelerometer's; the field of dip 60 degrees in the magnetometer's distortion.
        c5, s5 = math.cos(math.radians(5)), math.sin(math.radians(5))
        rows = []
        for _ in range(300):
            q = [rng.gauss(0, 1) for _ in range(4)]
            n = math.sqrt(sum(x * x for x in q))
            w, x, y, z = (v / n for v in q)
            c = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                 [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                 [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
            f_ned = [0.5, 0.0, math.sqrt(0.75)]
            body = [sum(c[k][i] * f_ned[k] for k in range(3)) for i in range(3)]
            mag = [c5 * body[0] + s5 * body[1], -s5 * body[0] + c5 * body[1], body[2]]
            a = [9.81 * -c[2][i] for i in range(3)]
            rows.append([1.1 * mag[0] + 0.2, 0.9 * mag[1] - 0.1, 1.03 * mag[2] + 0.05] + a)
        fit("fit_aligned3.json", ["--model", "axis", "--accel", "ax,ay,az"],
            log("imu.csv", "mx,my,mz,ax,ay,az", rows))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--magcal", help="the built magcal binary: add what its fit writes to the calibration seeds")
    args = parser.parse_args()
    estimator_seeds()
    csv_seeds()
    calibration_seeds()
    if args.magcal:
        fit_seeds(args.magcal)
