#!/usr/bin/env bash
# Tables 4 and 5 with the double- and the single-precision core side by side (docs/reproduction.md,
# "Single precision"), and the largest difference between them. Extra arguments go to both
# `locfuse reproduce` runs (e.g. --trajectories 5). Needs python3 (standard library only).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p locfuse
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
for p in f64 f32; do
  ./target/release/locfuse reproduce --record 0 --json --precision "$p" "$@" > "$dir/$p.json"
done
python3 - "$dir/f64.json" "$dir/f32.json" <<'PY'
import json, sys
a, b = (json.load(open(f)) for f in sys.argv[1:3])
keys = ["rmse_xyz_mm", "rmse_roll_mrad", "rmse_pitch_mrad", "rmse_yaw_mrad"]
worst = (0.0, "")
for ta, tb in zip(a["tables"], b["tables"]):
    print(f"\nslope {ta['slope_deg']:.0f}°: RMSE f64 / f32 (10⁻³ m, 10⁻³ rad)\n")
    print("| sensors | method | xyz | roll | pitch | yaw |")
    print("|---|---|---|---|---|---|")
    for ra, rb in zip(ta["rows"], tb["rows"]):
        cells = []
        for k in keys:
            x, y = ra[k], rb[k]
            cells.append(f"{x:.1f} / {y:.1f}")
            if x > 0:
                rel = abs(x - y) / x
                if rel > worst[0]:
                    worst = (rel, f"{ta['slope_deg']:.0f}° {ra['sensors']} {ra['method']} {k}: {x:.4f} vs {y:.4f}")
            elif y != 0:
                worst = (float("inf"), f"{ra['sensors']} {ra['method']} {k}: 0 vs {y}")
        print(f"| {ra['sensors']} | {ra['method']} | " + " | ".join(cells) + " |")
print("\nconsistency (within 3σ x, y, yaw; NEES), f64 / f32:")
for ca, cb in zip(a["consistency"], b["consistency"]):
    f = lambda c: ", ".join(f"{v:.3f}" for v in c["within_3_sigma_x_y_yaw"]) + f"; {c['nees_x_y_yaw']:.2f}"
    print(f"  {ca['method']:<10} {f(ca)}  /  {f(cb)}")
print(f"\nlargest relative difference of a table cell: {100 * worst[0]:.3f} % ({worst[1]})")
PY
