#!/usr/bin/env bash
# The main job on the shipped sample data: one chunk retimed, the default pipeline, and the shipped
# Lift policy rolled out in simulation, the 1x state policy against RACE, with videos.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=out/lift_quick
mkdir -p out/demo
echo "== retime one policy chunk (TOPP-RA, velocity/acceleration/torque limits x 0.9)"
$BIN/race retime sample_data/chunk_panda.json --robot panda --out out/demo/traj.npz --overwrite
echo "== the default pipeline: relabel the Lift demos, convert to LeRobot, retime the logged run, metrics, report"
$BIN/race run pipelines/lift_quick.toml
echo "== the shipped Lift policy in simulation: state-ff@1 (the policy as trained) against RACE, same initial states"
$BIN/race eval sim --policy sample_data/lift_policy --dataset sample_data/lift_ph.hdf5 --task Lift \
    --methods state-ff@1,race --smoothing 3 --lookahead 7 --episodes "${DEMO_EPISODES:-4}" --video 2 \
    --workers 2 --no-logs --out out/demo/rollouts --overwrite
echo "== key table"
$BIN/race report out/demo/rollouts "$OUT/retime_log.json" "$OUT/eval_log.json" --out out/demo/report.html \
    --title "race demo: the Lift policy rolled out, and the quick pipeline" --overwrite
echo "report (self-contained; the rollouts side by side): out/demo/report.html"
