"""The `fast` retiming backend: compiled (numba) RNEA, spline maps and TOPP-RA passes."""
