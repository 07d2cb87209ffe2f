#!/usr/bin/env python3
"""VQF against locfuse on every BROAD trial of a directory, side by side (docs/real-data.md).

    python3 -m venv /tmp/vqfenv && /tmp/vqfenv/bin/pip install vqf==2.1.2
    /tmp/vqfenv/bin/python scripts/vqf-compare.py [DIR] [--method mse] [--robot data/broad/robot.toml]
        [--short-rest] [--vqf PARAM=VALUE ...]

DIR defaults to LOCFUSE_BROAD_DIR, else data/broad. VQF (D. Laidig, T. Seel, Information Fusion
91, 2023; PyPI `vqf`, a development tool here, never a dependency of the crates) runs online
(`VQF.updateBatch`, causal), 9D, default parameters, on the sensor's own axes (z up: the logs'
FRD axes with y and z negated, the conversion undone); its 9D quaternion (sensor -> ENU) is turned
into FRD -> NED Z-Y-X angles and written as an estimate file, so that both estimators are scored
by the same `locfuse eval` (the BROAD metric: RMSE of the total, heading and inclination errors
over the movement phase, in degrees); for locfuse also the share of truth samples whose heading
error lies within three of its reported standard deviations. With --short-rest, both run on each trial cut to start 2 s
before its movement phase (the truth's first stamp) instead of after a rest of 30-45 s. --vqf
sets one of VQF's parameters (e.g. restBiasEstEnabled=False), for experiments only: the targets
are against VQF's defaults.

Data: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust Inertial
Orientation Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072 (CC BY 4.0).
"""

import argparse
import gzip
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from vqf import VQF

ROOT = Path(__file__).resolve().parent.parent
# The groups (BROAD trial numbers) and targets.
ROBOT_LIKE = {10, 15, 25}
FULL_RANGE = {1, 2, 4, 5, 6, 8, 9, 21, 24, 26}
MAGNETIC = {28, 30, 31, 32, 34, 35, 36}


def read_csv(d: Path, name: str) -> np.ndarray:
    p = d / name
    if not p.exists():
        p = d / (name + ".gz")
    opener = gzip.open if p.suffix == ".gz" else open
    with opener(p, "rt") as f:
        return np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)


def vqf_estimate(d: Path, out: Path, params: dict | None = None) -> None:
    imu = read_csv(d, "imu.csv")
    mag = read_csv(d, "magnetometer.csv")
    if len(imu) != len(mag) or not np.allclose(imu[:, 0], mag[:, 0]):
        sys.exit(f"{d}: VQF needs synchronous IMU and magnetometer samples")
    t = imu[:, 0]
    ts = float(np.median(np.diff(t)))
    flip = np.array([1.0, -1.0, -1.0])  # FRD <-> the sensor's z-up axes
    gyr = np.ascontiguousarray(imu[:, 1:4] * flip)
    acc = np.ascontiguousarray(imu[:, 4:7] * flip)
    mg = np.ascontiguousarray(mag[:, 1:4] * flip)
    q = VQF(ts, **(params or {})).updateBatch(gyr, acc, mg)["quat9D"]  # w, x, y, z: sensor -> ENU
    w, x, y, z = q.T
    # Rotation matrix sensor -> ENU, then NED <- ENU (swap x, y; negate z) and sensor <- FRD.
    r = np.empty((len(t), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    ned_enu = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    r = ned_enu @ r @ np.diag(flip)
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    pitch = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    with open(out, "w") as f:
        f.write("t,x,y,z,roll,pitch,yaw,mse_x,mse_y,mse_z,mse_roll,mse_pitch,mse_yaw\n")
        for row in zip(t, roll, pitch, yaw):
            f.write("%.9f,,,,%.12g,%.12g,%.12g,,,,0,0,0\n" % row)


def score(bin_: Path, d: Path, est: Path) -> tuple:
    truth = d / "ground_truth.csv"
    if not truth.exists():
        truth = d / "ground_truth.csv.gz"
    r = subprocess.run([bin_, "eval", "--truth", truth, "--estimate", est, "--json"],
                       check=True, capture_output=True, text=True)
    e = json.loads(r.stdout)
    return tuple(math.degrees(e[k]) for k in ("total_rmse_rad", "heading_rmse_rad", "inclination_rmse_rad"))


def cut_trial(d: Path, dst: Path) -> Path:
    """`d` with its IMU and magnetometer samples from 2 s before the truth's first stamp."""
    dst.mkdir(exist_ok=True)
    truth = read_csv(d, "ground_truth.csv")
    t0 = truth[0, 0] - 2.0
    heads = {"imu.csv": "t,gx,gy,gz,ax,ay,az", "magnetometer.csv": "t,mx,my,mz",
             "ground_truth.csv": "t,roll,pitch,yaw"}
    for name, head in heads.items():
        a = read_csv(d, name)
        if name != "ground_truth.csv":
            a = a[a[:, 0] >= t0]
        np.savetxt(dst / name, a, delimiter=",", header=head, comments="", fmt="%.10g")
    return dst


def within_3_sigma(d: Path, est: Path) -> float:
    """The share of truth samples whose heading error lies within three reported standard
    deviations of the estimate (`mse_yaw`) at the same stamp (1e-4 s)."""
    truth = read_csv(d, "ground_truth.csv")
    e = np.genfromtxt(est, delimiter=",", names=True)
    at = {round(t, 4): (y, m) for t, y, m in zip(e["t"], e["yaw"], e["mse_yaw"])}
    n = ok = 0
    for t, _, _, yaw in truth:
        if (v := at.get(round(t, 4))) is None:
            continue
        n += 1
        ok += abs((v[0] - yaw + math.pi) % (2 * math.pi) - math.pi) <= 3 * math.sqrt(v[1])
    return ok / n if n else math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir", nargs="?", default=os.environ.get("LOCFUSE_BROAD_DIR", str(ROOT / "data/broad")))
    ap.add_argument("--method", default="mse")
    ap.add_argument("--robot", default=str(ROOT / "data/broad/robot.toml"))
    ap.add_argument("--short-rest", action="store_true", help="cut each trial to 2 s of rest")
    ap.add_argument("--vqf", action="append", default=[], metavar="PARAM=VALUE",
                    help="a VQF parameter other than its default (experiments only)")
    a = ap.parse_args()
    params = {}
    for kv in a.vqf:
        k, _, v = kv.partition("=")
        params[k] = {"True": True, "False": False}[v] if v in ("True", "False") else float(v)
    subprocess.run(["cargo", "build", "--release", "--quiet", "--locked", "-p", "locfuse"], cwd=ROOT, check=True)
    bin_ = ROOT / "target/release/locfuse"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        est = Path(tmp) / "est.csv"
        for d in sorted(Path(a.dir).iterdir()):
            if not (d / "imu.csv").exists() and not (d / "imu.csv.gz").exists():
                continue
            if a.short_rest:
                d = cut_trial(d, Path(tmp) / d.name)
            vqf_estimate(d, est, params)
            v = score(bin_, d, est)
            subprocess.run([bin_, "fuse", d, "--robot", a.robot, "--method", a.method, "--out", est],
                           check=True, capture_output=True)
            ours = score(bin_, d, est) + (within_3_sigma(d, est),)
            rows.append((d.name, v, ours))
    print(f"{'trial':<43} {'VQF total':>9} {'heading':>8} {'inclin.':>8} | "
          f"{a.method + ' total':>10} {'heading':>8} {'inclin.':>8} {'yaw in 3σ':>9}  (RMSE, degrees)")
    for name, v, o in rows:
        print(f"{name:<43} {v[0]:9.2f} {v[1]:8.2f} {v[2]:8.2f} | {o[0]:10.2f} {o[1]:8.2f} {o[2]:8.2f} {o[3]:9.3f}")

    def group(label, ids, col, factor, cap):
        sel = [(v, o) for n, v, o in rows if int(n.split("_")[0]) in ids]
        if not sel:
            return
        mv = sum(v[col] for v, _ in sel) / len(sel)
        mo = sum(o[col] for _, o in sel) / len(sel)
        worst = max(o[col] - cap(v[col]) for v, o in sel)
        what = "heading" if col == 1 else "total"
        verdict = "met" if mo <= factor * mv and worst <= 0 else "NOT met"
        print(f"{label:<26} {what} mean: VQF {mv:.2f}, {a.method} {mo:.2f} (ratio {mo / mv:.2f}, "
              f"target <= {factor}); worst excess over its cap {worst:+.2f}; {verdict}")

    print()
    group("robot-like (10, 15, 25)", ROBOT_LIKE, 0, 1.2, lambda v: 2 * v + 0.5)
    group("full-range", FULL_RANGE, 0, 1.5, lambda v: 10.0)
    group("magnetic (28-36)", MAGNETIC, 1, 1.5, lambda v: math.inf)


if __name__ == "__main__":
    main()
