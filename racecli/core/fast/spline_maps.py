"""The chunk spline as a fixed linear map of Y = [q0; w_1..w_L; qd0] (shape (L+2, n)).

A clamped-start / natural-end cubic spline is linear in its data, so its values and derivatives at
the gridpoints, its piecewise coefficients and its curvature integral are matrices applied to Y;
they depend only on (L, dt, G) and are built once and cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline


@dataclass(frozen=True)
class SplineMaps:
    L: int
    dt: float
    G: int
    grid: np.ndarray  # (G,)
    E0: np.ndarray  # (G, L+2): q at gridpoints
    E1: np.ndarray  # q'
    E2: np.ndarray  # q''
    coef: np.ndarray  # (4, L, L+2): spline coefficients per knot interval (scipy's c layout)
    knots: np.ndarray  # (L+1,)
    ET: np.ndarray  # (3, L+2, G): [E0, E1, E2] transposed, contiguous (the compiled solver's layout)


@lru_cache(maxsize=256)
def spline_maps(L: int, dt: float, G: int) -> SplineMaps:
    knots = dt * np.arange(L + 1, dtype=float)
    grid = np.linspace(0.0, L * dt, G)
    basis = np.eye(L + 2)
    pts = basis[: L + 1]  # (L+1, L+2): column k is the k-th unit datum
    bc0 = basis[L + 1]  # start derivative data
    sp = CubicSpline(knots, pts, axis=0, bc_type=((1, bc0), (2, np.zeros(L + 2))))
    E = (sp(grid, 0), sp(grid, 1), sp(grid, 2))
    ET = np.ascontiguousarray(np.stack([e.T for e in E]))
    return SplineMaps(L, dt, G, grid, *E, np.array(sp.c), knots, ET)


@lru_cache(maxsize=256)
def curvature_form(L: int, dt: float, end_index: int) -> np.ndarray:
    """Q (L+2, L+2) with integral_0^{s_end} ||q''||^2 ds = sum_j Y[:, j]^T Q Y[:, j], s_end = knot end_index+1."""
    m = spline_maps(L, dt, 2)
    D2 = 2.0 * m.coef[1]  # q'' at the left end of each interval: 2 c1
    D2_end = D2 + 6.0 * m.coef[0] * dt  # at the right end
    e = end_index + 1
    Q = np.zeros((L + 2, L + 2))
    for k in range(e):
        a, b = D2[k], D2_end[k]
        Q += dt / 3.0 * (np.outer(a, a) + 0.5 * (np.outer(a, b) + np.outer(b, a)) + np.outer(b, b))
    return Q
