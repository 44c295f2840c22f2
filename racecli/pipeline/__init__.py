"""`race run`: chained stages from a TOML pipeline, skipping the ones whose inputs are unchanged."""
