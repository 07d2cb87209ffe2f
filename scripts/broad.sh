#!/usr/bin/env bash
# Attitude and heading on the BROAD trials (docs/real-data.md): both methods (and the paper's
# reading of its method), gyro + accelerometer + magnetometer, no odometry.
#
#   scripts/broad.sh [VARIANT]
#
# VARIANT changes data/broad/robot.toml for one experiment:
#   default      the file as it is
#   bound-only   accelerometer weighted by Eqs. (40)-(44) with the bound alone
#   norm-only    ... plus the norm weighting, without the innovation weighting
#   rest-cal     the gyro bias averaged over the first 25 s (the trials start at rest)
#   no-align     initial attitude 0 with a large RMS instead of aligned to the first samples
#   no-gyro-states  the EKF without its gyro bias and scale states (docs/real-data.md)
#   short-rest   each trial cut to start 2 s before its movement phase (the truth's first
#                stamp): a rest of 2 s instead of 30-45 s
# Data: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust Inertial
# Orientation Estimation", Data 6(7):72, 2021 (CC BY 4.0).
#
# The trials are those of LOCFUSE_BROAD_DIR (the full converted set) if it is set, else the
# three that ship in data/broad.
set -euo pipefail
cd "$(dirname "$0")/.."
variant=${1:-default}
data=${LOCFUSE_BROAD_DIR:-data/broad}
[ -d "$data" ] || { echo "$data: no such directory (LOCFUSE_BROAD_DIR names the BROAD trials)" >&2; exit 1; }
cargo build --release --quiet --locked -p locfuse
bin=target/release/locfuse
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
robot=$work/robot.toml
cp data/broad/robot.toml "$robot"
case $variant in
  bound-only) printf '%s\n' '/^own_accel_bound/a weight_by_norm = false\nweight_by_innovation = false' > "$work/sed" ;;
  norm-only) printf '%s\n' '/^own_accel_bound/a weight_by_innovation = false' > "$work/sed" ;;
  rest-cal) printf '%s\n' '/^rms_rad_per_s/a rest_calibration_s = 25.0' > "$work/sed" ;;
  default|short-rest) ;;
  no-align) printf '%s\n' '/^align_from_sensors/d' 's/^roll_pitch_rms_rad = .*/roll_pitch_rms_rad = 1.0/' 's/^yaw_rms_rad = .*/yaw_rms_rad = 3.0/' > "$work/sed" ;;
  no-gyro-states) printf '%s\n' '/^bias_rms_rad_per_s/d' '/^bias_walk_rad_per_s_per_sqrt_s/d' '/^scale_error_rms/d' > "$work/sed" ;;
  *) echo "unknown variant $variant" >&2; exit 2 ;;
esac
[ -f "$work/sed" ] && sed -i -f "$work/sed" "$robot"
printf '%-42s %-10s %9s %9s %9s  (RMSE, degrees; variant %s)\n' trial method total heading inclin. "$variant"
# One JSON field of `locfuse eval --json`, in degrees.
deg() { sed -n "s/.*\"$1\":\([^,}]*\).*/\1/p" "$work/eval.json" | awk '{ printf "%9.2f", $1 * 57.29577951308232 }'; }
for dir in "$data"/*/; do
  [ -e "$dir/imu.csv" ] || [ -e "$dir/imu.csv.gz" ] || continue
  trial=$(basename "$dir")
  if [ "$variant" = short-rest ]; then
    cut=$work/cut
    rm -rf "$cut" && mkdir "$cut"
    text() { if [ -e "$dir/$1" ]; then cat "$dir/$1"; else gzip -dc "$dir/$1.gz"; fi; }
    text ground_truth.csv > "$cut/ground_truth.csv"
    t0=$(awk -F, 'NR == 2 { print $1 - 2 }' "$cut/ground_truth.csv")
    for f in imu.csv magnetometer.csv; do
      text "$f" | awk -F, -v t0="$t0" 'NR == 1 || $1 >= t0' > "$cut/$f"
    done
    dir=$cut
  fi
  for method in mse mse-paper ekf; do
    if ! "$bin" fuse "$dir" --robot "$robot" --method "$method" --out "$work/est.csv" 2>"$work/err" ||
       ! "$bin" eval --truth "$dir/ground_truth.csv" --estimate "$work/est.csv" --json >"$work/eval.json" 2>>"$work/err"; then
      printf '%-42s %-10s failed: %s\n' "$trial" "$method" "$(tail -n 1 "$work/err")"
      continue
    fi
    printf '%-42s %-10s %s %s %s\n' "$trial" "$method" "$(deg total_rmse_rad)" "$(deg heading_rmse_rad)" "$(deg inclination_rmse_rad)"
  done
done
