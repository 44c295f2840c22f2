#!/usr/bin/env bash
# The shipped SO-101 policy (sample_data/so101_policy): ACT on the front camera + joint state,
# desired-next-state targets, trained with lerobot's own `lerobot-train` on the dataset
# `race relabel` makes of `race demos so101 --n 100 --seed 1 --camera-height 48`.
# Three stages: STEPS1 steps from scratch at lerobot's ACT learning rate (1e-5), then STEPS2 steps
# from those weights at 5e-5, then STEPS3 from those at 1e-4. Each stage resumes when interrupted.
# Usage: scripts/train_so101_policy.sh DEMOS_DIR OUT_DIR [STEPS1 [STEPS2 [STEPS3]]]
#   -> OUT_DIR/checkpoints/last/pretrained_model (stage 1), OUT_DIR.ft (stage 2), OUT_DIR.ft2 (stage 3)
set -euo pipefail
DEMOS=$1; OUT=$2; STEPS1=${3:-6000}; STEPS2=${4:-4000}; STEPS3=${5:-8000}
BIN=$(dirname "$0")/../.venv/bin
REL="$OUT.relabeled"
[ -d "$REL" ] || "$BIN/race" relabel "$DEMOS" "$REL"
export HF_HUB_OFFLINE=1 TQDM_DISABLE=1
COMMON=(--dataset.repo_id=local/so101_transfer --dataset.root="$REL" --policy.device=cpu --policy.push_to_hub=false
        --batch_size=16 --num_workers=1 --eval_freq=0 --wandb.enable=false)

done_stage() { [ -f "$1/checkpoints/last/pretrained_model/model.safetensors" ] &&
               grep -q "\"steps\": $2," "$1/checkpoints/last/pretrained_model/train_config.json" &&
               [ -d "$1/checkpoints/$(printf '%06d' "$2")" ]; }
resume() { "$BIN/lerobot-train" --config_path="$1/checkpoints/last/pretrained_model/train_config.json" --resume=true; }

if ! done_stage "$OUT" "$STEPS1"; then
    if [ -f "$OUT/checkpoints/last/pretrained_model/train_config.json" ]; then resume "$OUT"; else
    "$BIN/lerobot-train" "${COMMON[@]}" --policy.type=act \
        --policy.vision_backbone=resnet18 --policy.pretrained_backbone_weights=null \
        --policy.n_obs_steps=1 --policy.chunk_size=16 --policy.n_action_steps=8 \
        --policy.dim_model=128 --policy.dim_feedforward=512 --policy.n_heads=4 \
        --policy.n_encoder_layers=2 --policy.n_decoder_layers=1 --policy.latent_dim=16 \
        --steps="$STEPS1" --save_freq=500 --log_freq=50 --seed=1 --output_dir="$OUT"; fi
fi
if ! done_stage "$OUT.ft" "$STEPS2"; then
    if [ -f "$OUT.ft/checkpoints/last/pretrained_model/train_config.json" ]; then resume "$OUT.ft"; else
    "$BIN/lerobot-train" "${COMMON[@]}" --policy.path="$OUT/checkpoints/last/pretrained_model" \
        --policy.optimizer_lr=5e-5 --policy.optimizer_lr_backbone=5e-5 \
        --steps="$STEPS2" --save_freq=1000 --log_freq=100 --seed=2 --output_dir="$OUT.ft"; fi
fi
if ! done_stage "$OUT.ft2" "$STEPS3"; then
    if [ -f "$OUT.ft2/checkpoints/last/pretrained_model/train_config.json" ]; then resume "$OUT.ft2"; else
    "$BIN/lerobot-train" "${COMMON[@]}" --policy.path="$OUT.ft/checkpoints/last/pretrained_model" \
        --policy.optimizer_lr=1e-4 --policy.optimizer_lr_backbone=1e-4 \
        --steps="$STEPS3" --save_freq=2000 --log_freq=200 --seed=3 --output_dir="$OUT.ft2"; fi
fi
echo "policy: $OUT.ft2/checkpoints/last/pretrained_model (export: scripts/export_policy_fp16.py it sample_data/so101_policy)"
