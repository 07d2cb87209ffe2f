#!/usr/bin/env bash
# Instructions per fused step (valgrind's callgrind), the steady figure on a shared machine
# whose wall times vary: each benchmark of `cargo bench -p locfuse-core --bench step` runs 10 000
# and 30 000 iterations under callgrind, and the difference over 20 000 is one step.
#
#   scripts/step-instructions.sh
set -euo pipefail
cd "$(dirname "$0")/.."
command -v valgrind >/dev/null || { echo "valgrind is not installed" >&2; exit 1; }
bin=$(cargo bench -p locfuse-core --bench step --no-run --message-format=json 2>/dev/null |
  sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n 1)
[ -x "$bin" ] || { echo "no benchmark binary" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
count() { # filter, skip..., iterations
  local n=${*: -1} args=("${@:1:$#-1}")
  valgrind --tool=callgrind --callgrind-out-file="$work/out" "$bin" --bench "${args[@]}" \
    --sample-count 1 --sample-size "$n" >/dev/null 2>"$work/err"
  sed -n 's/.*Collected : \([0-9]*\).*/\1/p' "$work/err"
}
per_step() { echo $(( ($(count "$@" 30000) - $(count "$@" 10000)) / 20000 )); }
printf '%-52s %s\n' "step/mse_fusion Consistent (every sensor, odometry)" "$(per_step step/mse_fusion --skip attitude --skip Paper)"
printf '%-52s %s\n' "step/mse_fusion_attitude_stage (no odometry)" "$(per_step mse_fusion_attitude_stage)"
printf '%-52s %s\n' "step/ekf (every sensor)" "$(per_step step/ekf)"
