"""Training on desired-state targets with lerobot (optional extra `learn`)."""
