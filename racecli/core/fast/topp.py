"""Compiled TOPP-RA passes over stage constraint rows.

Each stage i holds rows ``lo_k <= a_k u + b_k x <= hi_k`` (two-sided, i.e. a pair of parallel
lines in (x, u)) plus the box ``x in [xlo_i, xhi_i]``. The controllable set of stage i is the
projection on x of {(x, u): rows, x + 2 d_i u in K_{i+1}}; its ends are the extreme roots of the
convex piecewise-linear g(x) = max_k lower_k(x) - min_k upper_k(x), found exactly by Newton steps
along the active lines. The forward pass takes the largest u at fixed x, with toppra's safeguards.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from racecli.core.fast.rnea import _coeffs_one, rnea as rnea_  # noqa: F401

A_EPS = 1e-10  # |a| below this: the row bounds x only
FEAS_TOL = 1e-9
TINY = 1e-8  # toppra.constants.TINY
MAX_TRIES = 10  # toppra.constants.MAX_TRIES


@njit(cache=True)
def _g(x, Ra, Rb, Rlo, Rhi, two_d, Klo, Khi, left):
    """(g, slope) at x; slope is the one-sided derivative towards smaller x (left) or larger x."""
    Lv = -np.inf
    Ls = 0.0
    Uv = np.inf
    Us = 0.0
    # next-stage set: Klo <= x + 2 d u <= Khi
    lo = (Klo - x) / two_d
    hi = (Khi - x) / two_d
    sl = -1.0 / two_d
    Lv, Ls, Uv, Us = lo, sl, hi, sl
    m = Ra.shape[0]
    for k in range(m):
        a = Ra[k]
        if abs(a) <= A_EPS:
            continue
        b = Rb[k]
        if a > 0:
            l = (Rlo[k] - b * x) / a
            u = (Rhi[k] - b * x) / a
        else:
            l = (Rhi[k] - b * x) / a
            u = (Rlo[k] - b * x) / a
        s = -b / a
        tol = 1e-13 * (1.0 + abs(l))
        if l > Lv + tol:
            Lv, Ls = l, s
        elif l >= Lv - tol:
            if (left and s < Ls) or ((not left) and s > Ls):
                Ls = s
            if l > Lv:
                Lv = l
        tol = 1e-13 * (1.0 + abs(u))
        if u < Uv - tol:
            Uv, Us = u, s
        elif u <= Uv + tol:
            if (left and s > Us) or ((not left) and s < Us):
                Us = s
            if u < Uv:
                Uv = u
    return Lv - Uv, Ls - Us, Uv, Lv


@njit(cache=True)
def _x_box(Ra, Rb, Rlo, Rhi, xlo, xhi):
    for k in range(Ra.shape[0]):
        if abs(Ra[k]) <= A_EPS:
            b = Rb[k]
            if b > A_EPS:
                xlo = max(xlo, Rlo[k] / b)
                xhi = min(xhi, Rhi[k] / b)
            elif b < -A_EPS:
                xlo = max(xlo, Rhi[k] / b)
                xhi = min(xhi, Rlo[k] / b)
            elif Rlo[k] > FEAS_TOL or Rhi[k] < -FEAS_TOL:
                return 1.0, -1.0
    return xlo, xhi


@njit(cache=True)
def _extreme(Ra, Rb, Rlo, Rhi, two_d, Klo, Khi, xlo, xhi, want_max):
    x = xhi if want_max else xlo
    for _ in range(100):
        g, s, Uv, Lv = _g(x, Ra, Rb, Rlo, Rhi, two_d, Klo, Khi, want_max)
        if g <= FEAS_TOL * (1.0 + abs(Uv)):
            return x
        if want_max:
            if s <= 0:
                return np.nan
            x = x - g / s
            if x < xlo - 1e-12:
                return np.nan
        else:
            if s >= 0:
                return np.nan
            x = x - g / s
            if x > xhi + 1e-12:
                return np.nan
    return np.nan


@njit(cache=True)
def backward(Ra, Rb, Rlo, Rhi, xmax, deltas, Kend_lo, Kend_hi, K):
    """K (N+1, 2) controllable sets; rows of NaN from the first empty stage down."""
    N = deltas.shape[0]
    K[:, :] = np.nan
    K[N, 0] = Kend_lo
    K[N, 1] = Kend_hi
    for i in range(N - 1, -1, -1):
        xlo, xhi = _x_box(Ra[i], Rb[i], Rlo[i], Rhi[i], 0.0, xmax[i])
        if xlo > xhi:
            return
        two_d = 2.0 * deltas[i]
        hi = _extreme(Ra[i], Rb[i], Rlo[i], Rhi[i], two_d, K[i + 1, 0], K[i + 1, 1], xlo, xhi, True)
        if np.isnan(hi):
            return
        lo = _extreme(Ra[i], Rb[i], Rlo[i], Rhi[i], two_d, K[i + 1, 0], K[i + 1, 1], xlo, hi, False)
        if np.isnan(lo):
            return
        K[i, 0] = max(lo, 0.0)
        K[i, 1] = hi


@njit(cache=True)
def forward(Ra, Rb, Rlo, Rhi, xmax, deltas, K, x0, xs):
    N = deltas.shape[0]
    xs[:] = np.nan
    xs[0] = x0
    i = 0
    tries = 0
    while i < N:
        x = xs[i]
        two_d = 2.0 * deltas[i]
        xlo, xhi = _x_box(Ra[i], Rb[i], Rlo[i], Rhi[i], 0.0, xmax[i])
        g, s, Uv, Lv = _g(x, Ra[i], Rb[i], Rlo[i], Rhi[i], two_d, K[i + 1, 0], K[i + 1, 1], True)
        ok = g <= FEAS_TOL * (1.0 + abs(Uv)) and x <= xhi + 1e-12 and x >= xlo - 1e-12
        if not ok:
            if i > 0 and tries < MAX_TRIES:
                xs[i] = max(x - TINY, 0.999 * x)
                tries += 1
                continue
            xs[i + 1 :] = np.nan
            return
        tries = 0
        x_next = x + two_d * Uv
        x_next = max(x_next - TINY, 0.9999 * x_next)
        xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
        i += 1


@njit(cache=True)
def _stage_rows(dqs, ddqs, A, B, C, alim, tlim, deltas, Ra, Rb, Rlo, Rhi):
    G, n = dqs.shape
    m = 2 * n
    for i in range(G):
        nxt = i + 1 if i < G - 1 else i
        d2 = 2.0 * deltas[i] if i < G - 1 else 0.0
        for j in range(n):
            # collocation rows at i: acceleration then torque
            Ra[i, j], Rb[i, j] = dqs[i, j], ddqs[i, j]
            Rlo[i, j], Rhi[i, j] = -alim[j], alim[j]
            Ra[i, n + j], Rb[i, n + j] = A[i, j], B[i, j]
            Rlo[i, n + j], Rhi[i, n + j] = -tlim[j] - C[i, j], tlim[j] - C[i, j]
            # interpolation rows: the constraint at i+1 reached with u held over the stage
            Ra[i, m + j], Rb[i, m + j] = dqs[nxt, j] + d2 * ddqs[nxt, j], ddqs[nxt, j]
            Rlo[i, m + j], Rhi[i, m + j] = -alim[j], alim[j]
            Ra[i, m + n + j], Rb[i, m + n + j] = A[nxt, j] + d2 * B[nxt, j], B[nxt, j]
            Rlo[i, m + n + j], Rhi[i, m + n + j] = -tlim[j] - C[nxt, j], tlim[j] - C[nxt, j]


def stage_rows(dqs, ddqs, A, B, C, alim, tlim, deltas):
    """Rows per stage with toppra's interpolation discretisation for acceleration and torque:
    collocation rows at i plus rows at i+1 with a' = a_{i+1} + 2 d_i b_{i+1} (the last stage
    repeats its own rows, as toppra does)."""
    G, n = dqs.shape
    shape = (G, 4 * n)
    Ra, Rb, Rlo, Rhi = np.empty(shape), np.empty(shape), np.empty(shape), np.empty(shape)
    _stage_rows(dqs, ddqs, A, B, C, np.ascontiguousarray(alim, dtype=float), np.ascontiguousarray(tlim, dtype=float),
                deltas, Ra, Rb, Rlo, Rhi)
    return Ra, Rb, Rlo, Rhi


@njit(cache=True)
def _velocity_xmax(dqs, vlim, out):
    """Per gridpoint: x <= min_j (v_j / |q'_j|)^2 (|q'| floored at 1e-8, as toppra)."""
    G, n = dqs.shape
    for g in range(G):
        best = np.inf
        for j in range(n):
            d = max(abs(dqs[g, j]), 1e-8)
            r = (vlim[j] / d) ** 2
            if r < best:
                best = r
        out[g] = best


def velocity_xmax(dqs, vlim):
    out = np.empty(dqs.shape[0])
    _velocity_xmax(np.ascontiguousarray(dqs), np.ascontiguousarray(vlim, dtype=float), out)
    return out


@njit(cache=True)
def dense_ratios(chain_args, coef, dt, grid, sd, M, vlim, alim, tlim):
    """Max |qd|/v, |qdd|/a, |tau|/tau over M+1 samples per segment of the constant-u time law."""
    Rp, pp, axes, mass, com, inertia, gravity = chain_args
    L = coef.shape[1]
    n = coef.shape[2]
    q = np.empty(n)
    qd = np.empty(n)
    qdd = np.empty(n)
    tau = np.empty(n)
    W = np.empty((n, 15))
    rv = 0.0
    ra = 0.0
    rt = 0.0
    for i in range(grid.shape[0] - 1):
        ds = grid[i + 1] - grid[i]
        sd0, sd1 = sd[i], sd[i + 1]
        if sd0 + sd1 <= 0:
            continue
        T = 2.0 * ds / (sd0 + sd1)
        u = (sd1 * sd1 - sd0 * sd0) / (2.0 * ds)
        for j in range(M + 1):
            t = T * j / M
            s = grid[i] + sd0 * t + 0.5 * u * t * t
            v = sd0 + u * t
            k = int(s / dt)
            if k > L - 1:
                k = L - 1
            if k < 0:
                k = 0
            x = s - k * dt
            for jj in range(n):
                c0, c1, c2, c3 = coef[0, k, jj], coef[1, k, jj], coef[2, k, jj], coef[3, k, jj]
                q[jj] = ((c0 * x + c1) * x + c2) * x + c3
                d1 = (3.0 * c0 * x + 2.0 * c1) * x + c2
                d2 = 6.0 * c0 * x + 2.0 * c1
                qd[jj] = d1 * v
                qdd[jj] = d2 * v * v + d1 * u
                r = abs(qd[jj]) / vlim[jj]
                if r > rv:
                    rv = r
                r = abs(qdd[jj]) / alim[jj]
                if r > ra:
                    ra = r
            rnea_(Rp, pp, axes, mass, com, inertia, gravity, q, qd, qdd, tau, W)
            for jj in range(n):
                r = abs(tau[jj]) / tlim[jj]
                if r > rt:
                    rt = r
    return rv, ra, rt


@njit(cache=True)
def solve_profile(E0, E1, E2, Y, chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, K, xs):
    """The whole profile in one compiled call: gridpoint path values (linear maps of Y), torque
    coefficients (fused RNEA), stage rows, velocity bound, backward and forward passes.
    Returns 0 (ok), 1 (empty controllable set), 2 (start not controllable), 3 (forward failed)."""
    G = E0.shape[0]
    n = Y.shape[1]
    m = Y.shape[0]
    qs = np.zeros((G, n))
    dqs = np.zeros((G, n))
    ddqs = np.zeros((G, n))
    for g in range(G):
        for k in range(m):
            e0, e1, e2 = E0[g, k], E1[g, k], E2[g, k]
            for j in range(n):
                y = Y[k, j]
                qs[g, j] += e0 * y
                dqs[g, j] += e1 * y
                ddqs[g, j] += e2 * y
    Rp, pp, axes, mass, com, inertia, gravity = chain_args
    A = np.empty((G, n))
    B = np.empty((G, n))
    C = np.empty((G, n))
    W = np.empty((n, 27))
    for g in range(G):
        _coeffs_one(Rp, pp, axes, mass, com, inertia, gravity, qs[g], dqs[g], ddqs[g], A[g], B[g], C[g], W)
    Ra = np.empty((G, 4 * n))
    Rb = np.empty((G, 4 * n))
    Rlo = np.empty((G, 4 * n))
    Rhi = np.empty((G, 4 * n))
    _stage_rows(dqs, ddqs, A, B, C, alim, tlim, deltas, Ra, Rb, Rlo, Rhi)
    xmax = np.empty(G)
    _velocity_xmax(dqs, vlim, xmax)
    backward(Ra, Rb, Rlo, Rhi, xmax, deltas, Kend_lo, Kend_hi, K)
    for g in range(G):
        if np.isnan(K[g, 0]) or np.isnan(K[g, 1]):
            return 1
    if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
        return 2
    forward(Ra, Rb, Rlo, Rhi, xmax, deltas, K, x0, xs)
    for g in range(G):
        if np.isnan(xs[g]):
            return 3
    return 0
