#!/usr/bin/env bash
# Run `matchfuse info --json` and `matchfuse check-poses` on every sample
# folder under a data directory (default ../shared/data), as the closing
# notes report them. Usage: tools/check_samples.sh [DATA_DIR] [GAP]
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-../shared/data}
gap=${2:-30}
cargo build --release --quiet
bin=target/release/matchfuse
export MATCHFUSE_NO_PROGRESS=1
for d in sun3d-2frag tum-fr1-pairs apc-shelf realsense-tote-50 formats/RGBD; do
  [ -d "$data/$d" ] || { echo "skip $d (not in $data)"; continue; }
  echo "== $d"
  $bin info "$data/$d" --json
  n=$($bin info "$data/$d" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["frames"])')
  g=$gap
  [ "$n" -le "$gap" ] && g=$(( n > 7 ? 7 : 1 ))
  $bin check-poses "$data/$d" --gap "$g" || true
done
