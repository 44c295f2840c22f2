"""robosuite adapters (optional extra `sim`)."""
