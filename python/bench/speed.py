"""Speed of pymagcal against the C++ library on the same samples (a benchmark, not a test).

    python python/bench/speed.py [--samples 1000000] [--repeats 5] [--readers 100000]

1. ``fit(refine=False, diagnostics=False)`` on 10^6 samples from a numpy array against the same
   work in C++ on the same samples: the two-step, diagnose() and the acceptance gates' assess(),
   which pymagcal.fit always runs (its ``quality``); the ratio of the two is the binding's cost
   (target 1.3x). The bare two-step is printed beside it. The C++ side is
   python/bench/cpp_fit_time.cpp, compiled here with the flags the module is built with (-O3,
   the system compiler).
2. The streaming accumulator fed in blocks of 10^4 from Python against the C++ loop.
3. What each log reader costs per million samples and its MB/s, measured on ``--readers``
   samples written by the readers' tests' writers and scaled linearly, with the targets of
   issue 34 (PASS/MISS); pyulog and pymavlink beside the native readers when installed.
Best of ``--repeats`` runs each.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "python", "tests"))

import pymagcal  # noqa: E402
from conftest import TRUTHS, simulate  # noqa: E402


def best(repeats, f):
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t)


def cpp_times(h, repeats, work, exe=None):
    if exe is None:
        exe = os.path.join(work, "cpp_fit_time")
        cmd = ["c++", "-std=c++17", "-O3", "-DNDEBUG", f"-I{ROOT}/include", "-isystem",
               "/usr/include/eigen3", os.path.join(HERE, "cpp_fit_time.cpp"), "-o", exe]
        subprocess.run(cmd, check=True)
    raw = os.path.join(work, "samples.f64")
    np.ascontiguousarray(h, dtype=np.float64).tofile(raw)
    out = subprocess.run([exe, raw, str(len(h)), str(repeats)], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def reader_costs(n, work):
    """{reader: (seconds per 10^6 samples, MB/s)} on ``n`` samples of each format."""
    import test_readers as tr
    from pathlib import Path
    rng = np.random.default_rng(1)
    a, b = TRUTHS["full"]
    h = simulate(rng, n, a, b, 50.0, 0.05)
    cases = {}
    csv = Path(work) / "log.csv"
    with open(csv, "w") as f:
        f.write("t,mx,my,mz\n")
        for i, r in enumerate(h):
            f.write(f"{i * 0.01},{r[0]},{r[1]},{r[2]}\n")
    cases["csv"] = (csv, lambda: pymagcal.readers.read_csv(str(csv)))
    ulg = Path(work) / "log.ulg"
    tr.write_ulog(ulg, h * 0.01)
    cases["ulog (native)"] = (ulg, lambda: pymagcal.readers.read_ulog(str(ulg)))
    dfb = Path(work) / "log.bin"
    tr.write_dataflash(dfb, np.round(h * 10), (0, 0, 0), (0, 0, 0), {})
    cases["dataflash (native)"] = (dfb, lambda: pymagcal.readers.read_dataflash(str(dfb)))
    dft = Path(work) / "log.log"
    dft.write_text(tr.df_text([np.round(h * 10)], names=("MAG",)))
    cases["dataflash text (native)"] = (dft, lambda: pymagcal.readers.read_dataflash(str(dft)))
    try:  # the libraries the native readers replaced, for comparison
        import pyulog
        cases["ulog (pyulog)"] = (ulg, lambda: pyulog.ULog(str(ulg), ["sensor_mag"]))
    except ImportError:
        pass
    try:
        from pymavlink import DFReader

        def mavlink():
            log = DFReader.DFReader_binary(str(dfb), zero_time_base=True)
            while log.recv_match(type=["MAG", "PARM"]) is not None:
                pass
        cases["dataflash (pymavlink, decode only)"] = (dfb, mavlink)
    except ImportError:
        pass
    try:
        import rosbags  # noqa: F401
        for storage in ("sqlite3", "mcap"):
            p = Path(work) / f"bag_{storage}"
            tr.write_ros2(p, h * 1e-6, storage)
            size = sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
            cases[f"ros2 {storage} (rosbags)"] = (size, (lambda q: lambda: pymagcal.readers.read_ros2(str(q)))(p))
    except ImportError:
        pass
    out = {}
    for name, (path, f) in cases.items():
        size = path if isinstance(path, int) else path.stat().st_size
        t = best(1, f)
        out[name] = (t * 1e6 / n, size / t / 1e6)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--readers", type=int, default=100_000, help="samples per reader measurement (0: skip)")
    ap.add_argument("--cpp", help="a cpp_fit_time already built (default: compile it here)")
    args = ap.parse_args()
    rng = np.random.default_rng(7)
    a, b = TRUTHS["axis"]
    h = simulate(rng, args.samples, a, b, 50.0, 0.05)
    hf = h.astype(np.float32)
    py = {
        "axis_double": best(args.repeats, lambda: pymagcal.fit(h, field=50.0, model="axis", diagnostics=False, refine=False)),
        "full_double": best(args.repeats, lambda: pymagcal.fit(h, field=50.0, model="full", diagnostics=False, refine=False)),
        "axis_float": best(args.repeats, lambda: pymagcal.fit(hf, field=50.0, model="axis", diagnostics=False, refine=False)),
    }

    def stream():
        acc = pymagcal.Accumulator(3, "axis")
        for k in range(0, len(h), 10_000):
            acc.add(h[k:k + 10_000])
        acc.solve(field=50.0)

    py["accumulator_axis_double"] = best(args.repeats, stream)
    py["auto_with_diagnostics_double"] = best(max(1, args.repeats // 2), lambda: pymagcal.fit(h, field=50.0))
    with tempfile.TemporaryDirectory() as work:
        cpp = cpp_times(h, args.repeats, work, args.cpp)
        print(f"pymagcal speed, {args.samples} samples (N, 3), best of {args.repeats}")
        print(f"{'':28s} {'python s':>10s} {'C++ s':>10s} {'ratio':>7s} {'C++ two-step alone s':>21s}")
        worst = 0.0
        for k in ("axis_double", "full_double", "axis_float"):
            ratio = py[k] / cpp[k + "_gated"]
            worst = max(worst, ratio)
            print(f"{k:28s} {py[k]:10.4f} {cpp[k + '_gated']:10.4f} {ratio:7.3f} {cpp[k]:21.4f}")
        k = "accumulator_axis_double"
        print(f"{k:28s} {py[k]:10.4f} {cpp[k]:10.4f} {py[k] / cpp[k]:7.3f}")
        print(f"target: fit within 1.3x of the same work in C++  {'PASS' if worst <= 1.3 else 'MISS'} "
              f"(worst {worst:.2f}x)")
        print(f"{'auto_with_diagnostics_double':28s} {py['auto_with_diagnostics_double']:10.4f}")
        if args.readers:
            costs = reader_costs(args.readers, work)
            print(f"readers, measured on {args.readers} samples: seconds per 10^6 samples, MB/s of the file")
            for k, (per_million, mbs) in costs.items():
                print(f"  {k:36s} {per_million:8.2f} s {mbs:9.1f} MB/s")
            # Issue 34's targets: the binary logs and ROS 2 at >= 50 MB/s, CSV at >= 200 MB/s, a
            # 10^6-sample DataFlash log read in <= 10 s.
            print("targets:")
            for k, limit in (("ulog (native)", 50.0), ("dataflash (native)", 50.0), ("csv", 200.0),
                             ("ros2 sqlite3 (rosbags)", 50.0), ("ros2 mcap (rosbags)", 50.0)):
                if k in costs:
                    print(f"  {k:36s} >= {limit:5.0f} MB/s  {'PASS' if costs[k][1] >= limit else 'MISS'} "
                          f"({costs[k][1]:.1f})")
            t = costs["dataflash (native)"][0]
            print(f"  {'dataflash, 10^6 samples':36s} <= 10 s      {'PASS' if t <= 10 else 'MISS'} ({t:.2f} s)")


if __name__ == "__main__":
    main()
