#!/usr/bin/env bash
# The main job on the shipped sample data (grows with the pipeline; see README).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=out/demo
mkdir -p "$OUT"
echo "== robot profile"
$BIN/race robots show panda
echo "== retime one policy chunk (TOPP-RA, velocity/acceleration/torque limits x 0.9)"
$BIN/race retime sample_data/chunk_panda.json --robot panda --out "$OUT/traj.npz" --overwrite
$BIN/race retime sample_data/chunk_panda.json --robot panda --json > "$OUT/retime.json"
if [ -f sample_data/run_panda.mcap ]; then
  echo "== what-if: retime a logged run offline"
  $BIN/race retime-log sample_data/run_panda.mcap --robot panda --out "$OUT/run_retimed.mcap" --overwrite
  $BIN/race eval log sample_data/run_panda.mcap --robot panda --demo-duration 3.0
  $BIN/race retime-log sample_data/run_panda.mcap --robot panda --sweep margin=0.5,0.9,1.0 --detail --json > "$OUT/retime_log.json"
  $BIN/race eval log sample_data/run_panda.mcap --robot panda --demo-duration 3.0 --json > "$OUT/eval_log.json"
  $BIN/race report "$OUT" --out "$OUT/report.html" --overwrite
fi
echo "demo outputs are in $OUT/"
