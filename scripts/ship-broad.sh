#!/usr/bin/env bash
# Makes the BROAD trials that ship with the repository (data/broad/TRIAL/*.csv.gz) from the
# converted full set (LOCFUSE_BROAD_DIR, see data/broad/README.md): every stream is cut 2 s after
# the last ground-truth sample (the rest at the end of each trial; the estimators are causal, so
# the estimate at every truth stamp is unchanged) and gzip-compressed (-9, no name or time stamp,
# so the output is the same bytes on every run).
#
#   LOCFUSE_BROAD_DIR=/path/to/broad scripts/ship-broad.sh
set -euo pipefail
cd "$(dirname "$0")/.."
src=${LOCFUSE_BROAD_DIR:?set LOCFUSE_BROAD_DIR to the directory of the converted BROAD trials}
for trial in 10_undisturbed_slow_translation_A 15_undisturbed_fast_translation_A 25_disturbed_tapping_B; do
  [ -f "$src/$trial/imu.csv" ] || { echo "$src/$trial/imu.csv is missing" >&2; exit 1; }
  end=$(tail -n 1 "$src/$trial/ground_truth.csv" | cut -d, -f1)
  mkdir -p "data/broad/$trial"
  for f in imu magnetometer ground_truth; do
    awk -F, -v end="$end" 'NR == 1 || $1 + 0 <= end + 2.0' "$src/$trial/$f.csv" |
      gzip -9 -n > "data/broad/$trial/$f.csv.gz"
  done
done
du -b data/broad/*/ | sort -k2
