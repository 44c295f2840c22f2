#!/usr/bin/env bash
# The shipped SO-101 policy: ACT on images + joint state, desired-next-state targets, trained with
# lerobot's own `lerobot-train` on the dataset `race relabel` made of `race demos so101`.
# Usage: scripts/train_so101_policy.sh DEMOS_DIR OUT_DIR [STEPS]   (resumes an interrupted run)
set -euo pipefail
DEMOS=$1; OUT=$2; STEPS=${3:-2500}
BIN=$(dirname "$0")/../.venv/bin
REL="$OUT.relabeled"
[ -d "$REL" ] || "$BIN/race" relabel "$DEMOS" "$REL"
export HF_HUB_OFFLINE=1 TQDM_DISABLE=1
if [ -f "$OUT/checkpoints/last/pretrained_model/train_config.json" ]; then
    exec "$BIN/lerobot-train" --config_path="$OUT/checkpoints/last/pretrained_model/train_config.json" --resume=true
fi
exec "$BIN/lerobot-train" --dataset.repo_id=local/so101_transfer --dataset.root="$REL" \
    --policy.type=act --policy.device=cpu --policy.push_to_hub=false \
    --policy.vision_backbone=resnet18 --policy.pretrained_backbone_weights=null \
    --policy.n_obs_steps=1 --policy.chunk_size=16 --policy.n_action_steps=8 \
    --policy.dim_model=128 --policy.dim_feedforward=512 --policy.n_heads=4 \
    --policy.n_encoder_layers=2 --policy.n_decoder_layers=1 --policy.latent_dim=16 \
    --steps="$STEPS" --batch_size=16 --num_workers=1 --save_freq=500 --log_freq=50 --eval_freq=0 \
    --seed=1 --wandb.enable=false --output_dir="$OUT"
