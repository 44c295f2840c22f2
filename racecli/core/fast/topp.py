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

from racecli.core.fast.rnea import coeffs_soa

A_EPS = 1e-10  # |a| below this: the row bounds x only
FEAS_TOL = 1e-9
TINY = 1e-8  # toppra.constants.TINY
MAX_TRIES = 10  # toppra.constants.MAX_TRIES
HI_GUESS = 1.02  # backward: first try the upper end below this times the next stage's


@njit(cache=True)
def _add_row(a, b, lo, hi, CL, CU, S, c, xlo, xhi):
    """One row lo <= a u + b x <= hi: as the parallel lines u >= CL + S x, u <= CU + S x
    (|a| > A_EPS), else folded into the x box. Returns (lines used, xlo, xhi)."""
    if abs(a) <= A_EPS:
        if b > A_EPS:
            xlo = max(xlo, lo / b)
            xhi = min(xhi, hi / b)
        elif b < -A_EPS:
            xlo = max(xlo, hi / b)
            xhi = min(xhi, lo / b)
        elif lo > FEAS_TOL or hi < -FEAS_TOL:
            xlo, xhi = 1.0, -1.0
        return c, xlo, xhi
    ia = 1.0 / a
    S[c] = -b * ia
    if a > 0:
        CL[c] = lo * ia
        CU[c] = hi * ia
    else:
        CL[c] = hi * ia
        CU[c] = lo * ia
    return c + 1, xlo, xhi


@njit(cache=True)
def _lines(dqT, ddqT, AT, BT, CT, vlim, alim, tlim, deltas, CL, CU, S, cnt, box):
    """Stage i's rows with toppra's interpolation discretisation for acceleration and torque
    (collocation rows at i, plus the rows at i+1 reached with u held over the stage:
    a' = a_{i+1} + 2 d_i b_{i+1}; the last stage repeats its own rows, as toppra does), as lines
    (divisions done once here, not per Newton step). The velocity bound x <= min_j (v_j/|q'_j|)^2
    (|q'| floored at 1e-8, as toppra) and rows with a ~ 0 form the box ``box[i]`` (xlo > xhi: empty).
    Inputs are (n, G): joints outermost."""
    stage_lines(dqT, ddqT, AT, BT, CT, vlim, alim, tlim, deltas, CL, CU, S, cnt, box, 0, dqT.shape[1])


@njit(cache=True)
def stage_lines(dqT, ddqT, AT, BT, CT, vlim, alim, tlim, deltas, CL, CU, S, cnt, box, first, end):
    """``_lines`` of the stages first .. end - 1 alone."""
    n, G = dqT.shape
    for i in range(first, end):
        nxt = i + 1 if i < G - 1 else i
        d2 = 2.0 * deltas[i] if i < G - 1 else 0.0
        xlo = 0.0
        xhi = np.inf
        for j in range(n):
            d = max(abs(dqT[j, i]), 1e-8)
            xhi = min(xhi, (vlim[j] / d) ** 2)
        CLi, CUi, Si = CL[i], CU[i], S[i]
        c = 0
        for j in range(n):
            al, tl = alim[j], tlim[j]
            c, xlo, xhi = _add_row(dqT[j, i], ddqT[j, i], -al, al, CLi, CUi, Si, c, xlo, xhi)
            c, xlo, xhi = _add_row(AT[j, i], BT[j, i], -tl - CT[j, i], tl - CT[j, i], CLi, CUi, Si, c, xlo, xhi)
            c, xlo, xhi = _add_row(dqT[j, nxt] + d2 * ddqT[j, nxt], ddqT[j, nxt], -al, al, CLi, CUi, Si, c, xlo, xhi)
            c, xlo, xhi = _add_row(AT[j, nxt] + d2 * BT[j, nxt], BT[j, nxt], -tl - CT[j, nxt], tl - CT[j, nxt], CLi, CUi,
                                   Si, c, xlo, xhi)
        cnt[i] = c
        box[i, 0] = xlo
        box[i, 1] = xhi


@njit(cache=True, fastmath=True)
def _bounds(x, CL, CU, S, c, inv2d, Klo, Khi):
    """(L, U) at x: the largest lower and smallest upper bound on u over the stage's lines and the
    next-stage set Klo <= x + 2 d u <= Khi (a branch-free reduction)."""
    Lv = (Klo - x) * inv2d
    Uv = (Khi - x) * inv2d
    for k in range(c):
        s = S[k]
        Lv = max(Lv, CL[k] + s * x)
        Uv = min(Uv, CU[k] + s * x)
    return Lv, Uv


BIG = 1e300  # finite sentinel (fastmath assumes no infinities)


@njit(cache=True, fastmath=True)
def _slope(x, Lv, Uv, CL, CU, S, c, inv2d, Klo, Khi, left):
    """The one-sided slope of g = L - U at x, towards smaller x (left) or larger: the extreme
    slopes among the lines that attain L and U at x (within 1e-13 relative); branch-free."""
    sl = -inv2d
    tl = Lv - 1e-13 * (1.0 + abs(Lv))
    tu = Uv + 1e-13 * (1.0 + abs(Uv))
    if left:  # smallest active lower slope, largest active upper slope
        Ls = sl if (Klo - x) * inv2d >= tl else BIG
        Us = sl if (Khi - x) * inv2d <= tu else -BIG
        for k in range(c):
            s = S[k]
            Ls = min(Ls, s if CL[k] + s * x >= tl else BIG)
            Us = max(Us, s if CU[k] + s * x <= tu else -BIG)
    else:
        Ls = sl if (Klo - x) * inv2d >= tl else -BIG
        Us = sl if (Khi - x) * inv2d <= tu else BIG
        for k in range(c):
            s = S[k]
            Ls = max(Ls, s if CL[k] + s * x >= tl else -BIG)
            Us = min(Us, s if CU[k] + s * x <= tu else BIG)
    return Ls - Us


@njit(cache=True)
def _extreme(CL, CU, S, c, inv2d, Klo, Khi, xlo, xhi, want_max):
    """The largest (want_max) or smallest x in [xlo, xhi] with g(x) <= 0 (g is convex and
    piecewise linear: Newton steps along the active lines reach it exactly); NaN when none."""
    x = xhi if want_max else xlo
    for _ in range(100):
        Lv, Uv = _bounds(x, CL, CU, S, c, inv2d, Klo, Khi)
        g = Lv - Uv
        if g <= FEAS_TOL * (1.0 + abs(Uv)):
            return x
        s = _slope(x, Lv, Uv, CL, CU, S, c, inv2d, Klo, Khi, want_max)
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
def backward(CL, CU, S, cnt, box, deltas, Kend_lo, Kend_hi, K):
    """K (N+1, 2) controllable sets; rows of NaN from the first empty stage down."""
    N = deltas.shape[0]
    K[N, 0] = Kend_lo
    K[N, 1] = Kend_hi
    backward_below(CL, CU, S, cnt, box, deltas, K, N)


@njit(cache=True)
def backward_below(CL, CU, S, cnt, box, deltas, K, top):
    """``backward`` for the sets K[0 .. top-1] alone, from K[top] (valid, as are those above it:
    the stages at and above ``top`` are unchanged since they were computed)."""
    K[:top, :] = np.nan
    for i in range(top - 1, -1, -1):
        xlo, xhi = box[i, 0], box[i, 1]
        if xlo > xhi:
            return
        inv2d = 0.5 / deltas[i]
        c = cnt[i]
        # the set changes little from stage to stage: first look for the upper end below a bound
        # just above the next stage's (fewer Newton steps); the full search when it is not there
        hi = np.nan
        x_try = HI_GUESS * K[i + 1, 1] + 1e-9
        if x_try < xhi:
            hi = _extreme(CL[i], CU[i], S[i], c, inv2d, K[i + 1, 0], K[i + 1, 1], xlo, x_try, True)
            if hi == x_try:  # feasible there: the end may lie further up
                hi = np.nan
        if np.isnan(hi):
            hi = _extreme(CL[i], CU[i], S[i], c, inv2d, K[i + 1, 0], K[i + 1, 1], xlo, xhi, True)
        if np.isnan(hi):
            return
        lo = _extreme(CL[i], CU[i], S[i], c, inv2d, K[i + 1, 0], K[i + 1, 1], xlo, hi, False)
        if np.isnan(lo):
            return
        K[i, 0] = max(lo, 0.0)
        K[i, 1] = hi


@njit(cache=True)
def forward(CL, CU, S, cnt, box, deltas, K, x0, xs):
    N = deltas.shape[0]
    xs[:] = np.nan
    xs[0] = x0
    i = 0
    tries = 0
    while i < N:
        x = xs[i]
        two_d = 2.0 * deltas[i]
        xlo, xhi = box[i, 0], box[i, 1]
        Lv, Uv = _bounds(x, CL[i], CU[i], S[i], cnt[i], 0.5 / deltas[i], K[i + 1, 0], K[i + 1, 1])
        g = Lv - Uv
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
def _alloc(G, n):
    """Scratch for one candidate: path values (3, n, G) and torque coefficients (3, n, G), the stage
    lines (3, G, 4n), line counts, the x box, and the RNEA's work arrays."""
    return (np.empty((3, n, G)), np.empty((3, n, G)), np.empty((3, G, 4 * n)), np.empty(G, dtype=np.int64),
            np.empty((G, 2)), np.empty((23, G)), np.empty((n, 27, G)))


@njit(cache=True)
def _build(ET, Y, chain_args, vlim, alim, tlim, deltas, bufs):
    """The stage lines of one candidate: path values at the gridpoints (the linear maps ET (3, m, G)
    applied to Y (m, n)), torque coefficients (three fused RNEA channels, gridpoints innermost),
    then the lines (into ``bufs``)."""
    P, T, Lns, cnt, box, ST, WT = bufs
    m, n = Y.shape
    G = ET.shape[2]
    for c in range(3):
        for j in range(n):
            out = P[c, j]
            for g in range(G):
                out[g] = 0.0
            for k in range(m):
                y = Y[k, j]
                e = ET[c, k]
                for g in range(G):
                    out[g] += y * e[g]
    Rp, pp, axes, mass, com, inertia, gravity, armature = chain_args
    coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, P[0], P[1], P[2], T[0], T[1], T[2], ST, WT)
    _lines(P[1], P[2], T[0], T[1], T[2], vlim, alim, tlim, deltas, Lns[0], Lns[1], Lns[2], cnt, box)


@njit(cache=True)
def _time_law(grid, xs, sd, t, u):
    """sd = sqrt(x), gridpoint times t and per-segment u of the constant-sddot time law (Timing's)."""
    G = grid.shape[0]
    for g in range(G):
        sd[g] = np.sqrt(max(xs[g], 0.0))
    t[0] = 0.0
    for g in range(G - 1):
        ds = grid[g + 1] - grid[g]
        den = sd[g] + sd[g + 1]
        t[g + 1] = t[g] + (2.0 * ds / den if den > 0 else np.inf)
        u[g] = (sd[g + 1] ** 2 - sd[g] ** 2) / (2.0 * ds) if ds > 0 else 0.0


@njit(cache=True)
def _solve_one(ET, Y, chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, K, xs, bufs, with_forward):
    """Status of one candidate (see solve_profile); K filled, and xs when ``with_forward``."""
    _build(ET, Y, chain_args, vlim, alim, tlim, deltas, bufs)
    Lns, cnt, box = bufs[2], bufs[3], bufs[4]
    CL, CU, S = Lns[0], Lns[1], Lns[2]
    backward(CL, CU, S, cnt, box, deltas, Kend_lo, Kend_hi, K)
    G = ET.shape[2]
    for g in range(G):
        if np.isnan(K[g, 0]) or np.isnan(K[g, 1]):
            return 1
    if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
        return 2
    if not with_forward:
        return 0
    forward(CL, CU, S, cnt, box, deltas, K, x0, xs)
    for g in range(G):
        if np.isnan(xs[g]):
            return 3
    return 0


@njit(cache=True)
def solve_profile(ET, Y, chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, grid, K, xs, sd, t, u):
    """The whole profile in one compiled call (path values, fused RNEA, rows, backward and forward
    passes, the time law). Returns 0 (ok), 1 (empty controllable set), 2 (start not controllable),
    3 (forward failed)."""
    bufs = _alloc(ET.shape[2], Y.shape[1])
    status = _solve_one(ET, Y, chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, K, xs, bufs, True)
    if status == 0:
        _time_law(grid, xs, sd, t, u)
    return status


@njit(cache=True)
def solve_batch(ET, Ys, chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, grid, k0, status, duration,
                with_forward):
    """N candidates sharing (L, dt, G) in one call: K0 (N, 2) of each and, with ``with_forward``,
    the status (as solve_profile) and time-optimal duration (inf unless status 0)."""
    G = ET.shape[2]
    bufs = _alloc(G, Ys.shape[2])
    K = np.empty((G, 2))
    xs, sd, t, u = np.empty(G), np.empty(G), np.empty(G), np.empty(G - 1)
    for c in range(Ys.shape[0]):
        st = _solve_one(ET, Ys[c], chain_args, vlim, alim, tlim, deltas, Kend_lo, Kend_hi, x0, K, xs, bufs, with_forward)
        k0[c, 0] = K[0, 0]
        k0[c, 1] = K[0, 1]
        status[c] = st
        duration[c] = np.inf
        if st == 0 and with_forward:
            _time_law(grid, xs, sd, t, u)
            duration[c] = t[G - 1]
