"""The README's real-data figures, in the manner of Gebre-Egziabher et al.'s Figures 5-7: the
locus before and after calibration, the heading error over time, and the field magnitude before
and after, on BROAD trials 32 and 33 (a magnet fixed 1 cm / 2 cm from the IMU from t ~ 33 s to
~ 97 s; Laidig, Caruso, Cereatti & Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0).

    python examples/python/broad_figures.py [--data DIR] [--out DIR]

Needs the recordings (``../shared/data/broad`` beside the repository, or --data) and matplotlib
(``pip install './python[plot]'``). For each trial: the calibration window found by
``pymagcal.calibration_window`` (what ``magcal fit`` does by default), the refined automatic
fit on it with no field given, and the heading error as tests/test_broad.cpp measures it: the
calibrated field rotated into the lab's east-north-up frame with the optical reference, its
azimuth's deviation from its circular mean (which absorbs declination and the lab's yaw).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import pymagcal
import pymagcal.readers

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "..", "..", "shared", "data", "broad")
TRIALS = (("32_disturbed_attached_magnet_1cm.csv", "trial 32, magnet at 1 cm"),
          ("33_disturbed_attached_magnet_2cm.csv", "trial 33, magnet at 2 cm"))


def rotate(q, v):
    """v_enu = q v q^-1 for unit quaternions q = (w, x, y, z), row by row."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def azimuth_error(q, field, keep):
    """Lab-frame azimuth (deg, east of the lab's north) minus its circular mean over `keep`,
    every row."""
    enu = rotate(q, field)
    psi = np.arctan2(enu[:, 0], enu[:, 1])
    mean = np.arctan2(np.sin(psi[keep]).mean(), np.cos(psi[keep]).mean())
    return np.degrees((psi - mean + np.pi) % (2 * np.pi) - np.pi)


def load(path):
    cols = ("t_s", "mx_uT", "my_uT", "mz_uT", "gx_radps", "gy_radps", "gz_radps", "qw", "qx", "qy", "qz")
    with open(path) as f:
        header = f.readline().strip().split(",")
    a = np.genfromtxt(path, delimiter=",", skip_header=1)
    return {c: a[:, header.index(c)] for c in cols}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--out", default=".")
    args = ap.parse_args()
    if not os.path.exists(os.path.join(args.data, TRIALS[0][0])):
        print(f"no BROAD recordings in {os.path.normpath(args.data)}: nothing to draw", file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig5, ax5 = plt.subplots(2, 2, figsize=(10, 9.6))
    fig6, ax6 = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True)
    fig7, ax7 = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True)
    for row, (name, label) in enumerate(TRIALS):
        d = load(os.path.join(args.data, name))
        t = d["t_s"]
        h = np.column_stack([d["mx_uT"], d["my_uT"], d["mz_uT"]])
        q = np.column_stack([d["qw"], d["qx"], d["qy"], d["qz"]])
        seen = np.all(np.isfinite(q), axis=1)
        q[~seen] = (1.0, 0.0, 0.0, 0.0)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        slow = np.linalg.norm(np.column_stack([d["gx_radps"], d["gy_radps"], d["gz_radps"]]), axis=1) < 1.0
        w = pymagcal.calibration_window(h, t)
        if w["status"] != "ok":
            print(f"{name}: no window: {w['reason']}", file=sys.stderr)
            return 1
        win = slice(w["begin"], w["end"])
        cal = pymagcal.fit(h[win])
        if not cal.ok:
            print(f"{name}: {cal.status}: {cal.reason}", file=sys.stderr)
            return 1
        m = cal.apply(h)
        inside = np.zeros(len(t), bool)
        inside[win] = True
        keep = inside & seen & slow
        core = seen & slow & (t >= 45.0) & (t <= 90.0)  # the hand-chosen window of the README's table

        def rms(field, over=keep):  # about the circular mean over the same samples
            return float(np.sqrt(np.mean(azimuth_error(q, field, over)[over] ** 2)))

        raw_err = azimuth_error(q, h, core)  # drawn about the mean over [45, 90] s
        cal_err = azimuth_error(q, m, core)
        print(f"{name}: window [{w['t0']:.2f}, {w['t1']:.2f}] s, model {cal.model}; heading RMS over it "
              f"(reference seen, |omega| < 1 rad/s, {keep.sum()} samples): raw {rms(h):.2f} deg, "
              f"calibrated {rms(m):.2f} deg; over [45, 90] s raw {rms(h, core):.2f}, calibrated "
              f"{rms(m, core):.2f} deg; |B| sd raw {np.linalg.norm(h[win], axis=1).std():.2f} uT, "
              f"calibrated {np.linalg.norm(m[win], axis=1).std():.3f} uT")

        # Figure 5: the locus, before (x-y, x-z of the readings) and after (the calibrated field).
        for col, (v, title) in enumerate(((h[win][::4], "raw readings"), (m[win][::4], "calibrated"))):
            a = ax5[row, col]
            a.plot(v[:, 0], v[:, 1], ".", ms=0.6, alpha=0.5, label="x-y")
            a.plot(v[:, 0], v[:, 2], ".", ms=0.6, alpha=0.5, label="x-z")
            if col == 1:
                c = np.linspace(0, 2 * np.pi, 361)
                r = cal.field_strength
                a.plot(r * np.cos(c), r * np.sin(c), "k-", lw=0.8, label=f"|B| = {r:.1f} uT")
            a.set_aspect("equal")
            a.set_title(f"{label}: {title}", fontsize=9)
            a.set_xlabel("uT")
            a.legend(loc="upper right", markerscale=10, fontsize=7)
        # Figure 6: the heading error over time (samples with a reference and |omega| < 1 rad/s).
        a = ax6[row]
        span = seen & slow & (t > 25) & (t < 105)
        a.plot(t[span], raw_err[span], ".", ms=1.2, color="0.6",
               label=f"raw ({rms(h, core):.1f} deg RMS over [45, 90] s)")
        a.plot(t[span], cal_err[span], ".", ms=1.2, color="C3",
               label=f"calibrated ({rms(m, core):.2f} deg RMS over [45, 90] s, {rms(m):.1f} over the window)")
        a.axvspan(w["t0"], w["t1"], color="C0", alpha=0.08, label="window found")
        a.set_ylim(-40, 40)
        a.set_ylabel("heading error, deg")
        a.set_title(label, fontsize=9)
        a.legend(loc="lower left", fontsize=7, markerscale=6)
        # Figure 7: |B| before and after, over the trial.
        a = ax7[row]
        a.plot(t, np.linalg.norm(h, axis=1), lw=0.4, color="0.6", label="raw |h|")
        a.plot(t[win], np.linalg.norm(m[win], axis=1), lw=0.4, color="C3", label="calibrated |W (h - b)|")
        a.axvspan(w["t0"], w["t1"], color="C0", alpha=0.08, label="window found")
        a.set_ylabel("uT")
        a.set_title(label, fontsize=9)
        a.legend(loc="upper right", fontsize=7)
    ax6[-1].set_xlabel("t, s")
    ax7[-1].set_xlabel("t, s")
    credit = "BROAD (Laidig et al., Data 6(7), 2021, CC BY 4.0); magcal, refined automatic fit, no field given"
    for fig, stem in ((fig5, "broad_locus"), (fig6, "broad_heading"), (fig7, "broad_magnitude")):
        fig.text(0.01, 0.005, credit, fontsize=7, color="0.4")
        fig.tight_layout(rect=(0, 0.02, 1, 1))
        out = os.path.join(args.out, stem + ".png")
        fig.savefig(out, dpi=90)
        print("wrote", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
