#!/usr/bin/env bash
# Ceiling landmarks from camera frames, end to end (docs/landmarks.md): simulate with rendered
# frames, detect, fuse, evaluate.
#
#   scripts/landmarks.sh [SEED] [DURATION_S]
#
# flat:  position RMSE with the marks detected in the frames, against the same run fused with
#        the simulator's ideal detections (camera/ideal_markers.csv, the exact projections) at
#        the same rate;
# hills: position RMSE with tilt-aware fixes, against the vertical-camera model
#        (fuse --level-camera), both from the detected marks, with frames at 1 Hz and at 5 Hz;
# distorted: the detector on frames of a barrel-distorted lens.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:-3}
duration=${2:-100}
cargo build --release --quiet --locked -p locfuse
bin=target/release/locfuse
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
rmse() { "$bin" eval --truth "$1/ground_truth.csv" --estimate "$2" --json | python3 -c 'import json,sys; d=json.load(sys.stdin); print("%.2f" % (d["rmse_xyz_m"] * 1e3))'; }
for run in flat:1 hills:1 hills:5; do
  scenario=${run%:*}
  rate=${run#*:}
  d=$work/$scenario-$rate
  "$bin" simulate --scenario "$scenario" --duration "$duration" --seed "$seed" --camera --set mark_size=0.25 \
    --set landmark_rate="$rate" --out "$d" 2>/dev/null
  "$bin" detect "$d" 2>&1 | tail -1
  "$bin" fuse "$d" --out "$d-detected.csv" 2>/dev/null
  detected=$(rmse "$d" "$d-detected.csv")
  if [ "$scenario" = flat ]; then
    ideal=$work/ideal
    mkdir "$ideal"
    cp "$d"/*.csv "$d/robot.toml" "$ideal/"
    cp "$d/camera/ideal_markers.csv" "$ideal/markers.csv"
    "$bin" fuse "$ideal" --out "$work/flat-ideal.csv" 2>/dev/null
    ideal_rmse=$(rmse "$d" "$work/flat-ideal.csv")
    echo "flat: position RMSE $detected mm with detected marks, $ideal_rmse mm with ideal detections (ratio $(python3 -c "print('%.2f' % ($detected / $ideal_rmse))"))"
  else
    "$bin" fuse "$d" --level-camera --out "$d-level.csv" 2>/dev/null
    level=$(rmse "$d" "$d-level.csv")
    echo "hills, frames at $rate Hz: position RMSE $detected mm with tilt-aware fixes, $level mm with the vertical-camera model (ratio $(python3 -c "print('%.2f' % ($level / $detected))"))"
  fi
done
# distortion: detected centres and angles against the camera model's exact projections
# (camera/ideal_markers.csv) on frames of a barrel-distorted lens.
d=$work/distorted
"$bin" simulate --scenario flat --duration "$duration" --seed "$seed" --camera --set mark_size=0.25 \
  --set camera_k1=-0.25 --set camera_k2=0.05 --out "$d" 2>/dev/null
"$bin" detect "$d" 2>/dev/null
python3 - "$d" <<'PY'
import csv, math, sys
d = sys.argv[1]
det = {(r["t"], r["id"]): r for r in csv.DictReader(open(f"{d}/markers.csv"))}
ideal = list(csv.DictReader(open(f"{d}/camera/ideal_markers.csv")))
e2 = a2 = 0.0
n = 0
for r in ideal:
    m = det.get((r["t"], r["id"]))
    if m is None:
        continue
    n += 1
    e2 += (float(m["u"]) - float(r["u"])) ** 2 + (float(m["v"]) - float(r["v"])) ** 2
    a2 += ((float(m["psi"]) - float(r["psi"]) + math.pi) % (2 * math.pi) - math.pi) ** 2
print(f"distorted (k1 = -0.25, k2 = 0.05): {n} of {len(ideal)} ideal detections found; "
      f"centre RMS {math.sqrt(e2 / n):.3f} px, angle RMS {math.degrees(math.sqrt(a2 / n)):.3f} deg")
PY
