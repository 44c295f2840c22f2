#!/usr/bin/env bash
# The main job on the shipped sample data: the default pipeline, plus a single-chunk example.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=out/lift_quick
mkdir -p out/demo
echo "== retime one policy chunk (TOPP-RA, velocity/acceleration/torque limits x 0.9)"
$BIN/race retime sample_data/chunk_panda.json --robot panda --out out/demo/traj.npz --overwrite
echo "== the default pipeline: relabel the Lift demos, convert to LeRobot, retime the logged run, metrics, report"
$BIN/race run pipelines/lift_quick.toml
echo "== key table"
# (the pipeline's own report is $OUT/report.html; this copy only prints the table, so that a rerun
# of the pipeline finds its report unchanged and skips the stage)
$BIN/race report "$OUT/retime_log.json" "$OUT/eval_log.json" --out out/demo/key_table.html --title "race: Lift quick pipeline" --overwrite
echo "report: $OUT/report.html (open it in a browser; it is self-contained)"
