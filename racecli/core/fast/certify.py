"""Certifying a TOPP-RA plan between gridpoints: an exact check and cutting planes.

Along a stage ``[s_i, s_i+1]`` the time law holds ``sddot = u_i`` constant, so the squared path
velocity is linear in ``s``: ``x(s) = x_i + 2 u_i (s - s_i)``. On a cubic-spline path that makes

* the joint acceleration ``q''(s) x(s) + q'(s) u_i`` a quadratic in ``s`` on each knot interval:
  its largest magnitude is at an end or at the vertex, found exactly;
* the joint velocity ``q'(s) sqrt(x(s))`` extreme only at an end or where the acceleration is zero
  (roots of that quadratic), found exactly;
* the torque ``A(s) u_i + B(s) x(s) + C(s)`` (``A = M q'``, ``B = M q'' + q'^T C q'``, ``C = g``:
  the coefficients depend on the path only) checked at ``D + 1`` points per stage, the
  coefficients computed once per chunk: at the gridpoints for every stage, inside a stage once a
  torque at either of its ends exceeds ``screen_above`` of its limit (below that, the stage's two
  ends are checked).

Each of these quantities, at any point ``s_i + sigma`` inside stage ``i``, is *linear* in the
stage's variables ``(u_i, x_i)``: ``velocity^2 = q'^2 x_i + 2 sigma q'^2 u_i``, ``acceleration =
(q' + 2 sigma q'') u_i + q'' x_i``, ``torque = (A + 2 sigma B) u_i + B x_i + C``. So where the
check finds a limit exceeded, that point becomes one more exact constraint row of its stage (a
cutting plane) and the problem is solved again with it: the solution then honours the limit at
that point exactly, and nothing else is tightened (no slower plan elsewhere on the chunk).

Where a stage exceeds a limit by more than ``refine_above`` (a discretisation effect: the stage is
too long for the path's curvature), it is split in two instead, and the cuts found so far are
kept as rows of the refined grid.

``check_plan`` is shared by both solvers (the toppra solver feeds it pinocchio's coefficients);
``certify`` is the whole loop for the compiled solver in one call.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from racecli.core.certification import (
    CERTIFIED,
    FORWARD_FAILED,
    NOT_CERTIFIED,
    NOT_CONTROLLABLE,
    STALLS,
    START_NOT_CONTROLLABLE,
)
from racecli.core.fast.rnea import coeffs_soa
from racecli.core.fast.topp import _add_row, _lines, _time_law, backward_below, forward, stage_lines

ROW_FIELDS = 5  # a row: (stage, a, b, lo, hi) meaning lo <= a u + b x <= hi at that stage
CUT_FIELDS = 8  # a cut: (s, at a stage's end, kind, joint, c1, c2, c3, limit): a point where a limit must hold
MAX_CUTS = 2048  # cuts one chunk may collect
VELOCITY, ACCELERATION, TORQUE = 0, 1, 2  # kinds: c1 = q'; c1, c2 = q', q''; c1, c2, c3 = A, B, C of the torque


@njit(cache=True)
def _cut(cuts, r, s, at_end, kind, j, c1, c2, c3, lim):
    cuts[r, 0] = s
    cuts[r, 1] = 1.0 if at_end else 0.0
    cuts[r, 2] = kind
    cuts[r, 3] = j
    cuts[r, 4] = c1
    cuts[r, 5] = c2
    cuts[r, 6] = c3
    cuts[r, 7] = lim


@njit(cache=True)
def stage_of(grid, s, at_end):
    """The stage holding s: the one ending at s when ``at_end``, else the one starting at or before it."""
    G = grid.shape[0]
    if at_end:
        i = np.searchsorted(grid, s) - 1
    else:
        i = np.searchsorted(grid, s, side="right") - 1
    return min(max(i, 0), G - 2)


@njit(cache=True)
def rows_of(cuts, count, grid, rows):
    """The constraint rows (stage, a, b, lo, hi) of ``count`` cuts on the grid ``grid``."""
    for r in range(count):
        s, kind, c1, c2, c3, lim = cuts[r, 0], int(cuts[r, 2]), cuts[r, 4], cuts[r, 5], cuts[r, 6], cuts[r, 7]
        i = stage_of(grid, s, cuts[r, 1] > 0.5)
        sig = s - grid[i]
        rows[r, 0] = i
        if kind == VELOCITY:
            rows[r, 1] = 2.0 * sig * c1 * c1
            rows[r, 2] = c1 * c1
            rows[r, 3] = -lim * lim
            rows[r, 4] = lim * lim
        elif kind == ACCELERATION:
            rows[r, 1] = c1 + 2.0 * sig * c2
            rows[r, 2] = c2
            rows[r, 3] = -lim
            rows[r, 4] = lim
        else:
            rows[r, 1] = c1 + 2.0 * sig * c2
            rows[r, 2] = c2
            rows[r, 3] = -lim - c3
            rows[r, 4] = lim - c3


@njit(cache=True)
def path_coefficients(coef_map, Y, out):
    """out (4, L, n) = the spline's per-interval coefficients of the chunk Y (m, n), from the
    linear map coef_map (4, L, m) (scipy's layout: c0 x^3 + c1 x^2 + c2 x + c3)."""
    L, m = coef_map.shape[1], coef_map.shape[2]
    n = Y.shape[1]
    for c in range(4):
        for k in range(L):
            for j in range(n):
                acc = 0.0
                for r in range(m):
                    acc += coef_map[c, k, r] * Y[r, j]
                out[c, k, j] = acc


@njit(cache=True)
def _piece(L, dt, s):
    """(knot interval, offset into it) of path position s on a spline of L intervals dt long."""
    kk = min(max(int(s / dt), 0), L - 1)
    return kk, s - kk * dt


@njit(cache=True)
def _derivatives(coef, dt, s, j):
    """(q'_j, q''_j) at path position s."""
    kk, x = _piece(coef.shape[1], dt, s)
    c0, c1, c2 = coef[0, kk, j], coef[1, kk, j], coef[2, kk, j]
    return (3.0 * c0 * x + 2.0 * c1) * x + c2, 6.0 * c0 * x + 2.0 * c1


@njit(cache=True)
def _eval_piece(c0, c1, c2, xl, X0, u):
    """(q', q'', x(s), joint velocity, joint acceleration) at local offset xl on a knot interval."""
    d1 = (3.0 * c0 * xl + 2.0 * c1) * xl + c2
    d2 = 6.0 * c0 * xl + 2.0 * c1
    X = X0 + 2.0 * u * xl
    if X < 0.0:
        X = 0.0
    return d1, d2, X, d1 * np.sqrt(X), d2 * X + d1 * u


@njit(cache=True)
def check_plan(coef, dt, grid, sd, uu, D, TA, TB, TC, have, vlim, alim, tlim, cut_above, slack, cuts, ncuts_max,
               worst, skip, stage_r):
    """Exact velocity and acceleration maxima and torques at D + 1 points per stage of the time law
    (gridpoints ``grid``, path velocities ``sd``, per-stage ``uu``) on the path with spline
    coefficients ``coef`` (4, L, n) (knots ``dt`` apart). TA, TB, TC (n, (G-1) D + 1): the torque
    coefficients at ``s_i + (s_i+1 - s_i) m / D``; on a stage whose ``have`` is False only its two
    ends are checked (``screen``: its torques are far below the limits).

    Returns (velocity ratio, acceleration ratio, torque ratio, cuts written); ``worst`` (G-1) the
    largest ratio on each stage. For every stage, joint and kind whose worst ratio exceeds
    ``cut_above``, one cut at that worst point, with the limit times (1 - slack), goes into
    ``cuts`` (up to ``ncuts_max``; fields as CUT_FIELDS).

    ``stage_r`` (G-1, 3): each stage's velocity, acceleration and torque ratio, written for the
    stages checked; a stage whose ``skip`` is True is not checked and its ``stage_r`` row is taken
    as it is (the caller's: a stage whose time law, screening and path are those of an earlier
    check that found it within the limits)."""
    L = coef.shape[1]
    n = coef.shape[2]
    G = grid.shape[0]
    rv = 0.0
    ra = 0.0
    rt = 0.0
    nr = 0
    cand = np.empty(5)
    for i in range(G - 1):
        if skip[i]:
            rv = max(rv, stage_r[i, 0])
            ra = max(ra, stage_r[i, 1])
            rt = max(rt, stage_r[i, 2])
            worst[i] = max(stage_r[i, 0], max(stage_r[i, 1], stage_r[i, 2]))
            continue
        s0 = grid[i]
        s1 = grid[i + 1]
        xi = sd[i] * sd[i]
        u = uu[i]
        k_lo = int(s0 / dt)
        if k_lo > L - 1:
            k_lo = L - 1
        k_hi = int(s1 / dt)
        if k_hi > L - 1:
            k_hi = L - 1
        ws = 0.0
        sv = 0.0
        sa = 0.0
        st = 0.0
        for j in range(n):
            wv = -1.0
            wv_s = s0
            wa = -1.0
            wa_s = s0
            for kk in range(k_lo, k_hi + 1):
                base = kk * dt
                p0 = max(s0, base)
                p1 = s1 if kk == L - 1 else min(s1, base + dt)
                if p1 < p0:
                    continue
                c0, c1, c2 = coef[0, kk, j], coef[1, kk, j], coef[2, kk, j]
                X0 = xi + 2.0 * u * (base - s0)
                xa = p0 - base
                xb = p1 - base
                # candidates: the ends, the vertex of the acceleration quadratic, its roots
                Q2 = 15.0 * c0 * u
                Q1 = 6.0 * c0 * X0 + 6.0 * c1 * u
                Q0 = 2.0 * c1 * X0 + c2 * u
                nc = 2
                cand[0] = xa
                cand[1] = xb
                if abs(Q2) > 1e-300:
                    xv = -Q1 / (2.0 * Q2)
                    if xa < xv < xb:
                        cand[nc] = xv
                        nc += 1
                    disc = Q1 * Q1 - 4.0 * Q2 * Q0
                    if disc >= 0.0:
                        sq = np.sqrt(disc)
                        qq = -0.5 * (Q1 + sq) if Q1 >= 0 else -0.5 * (Q1 - sq)
                        r1 = qq / Q2
                        if xa < r1 < xb:
                            cand[nc] = r1
                            nc += 1
                        if qq != 0.0:
                            r2 = Q0 / qq
                            if xa < r2 < xb:
                                cand[nc] = r2
                                nc += 1
                elif abs(Q1) > 1e-300:
                    r1 = -Q0 / Q1
                    if xa < r1 < xb:
                        cand[nc] = r1
                        nc += 1
                for c in range(nc):
                    xl = cand[c]
                    d1, d2, X, qd, qdd = _eval_piece(c0, c1, c2, xl, X0, u)
                    r = abs(qd) / vlim[j]
                    if r > wv:
                        wv = r
                        wv_s = base + xl
                    r = abs(qdd) / alim[j]
                    if r > wa:
                        wa = r
                        wa_s = base + xl
            sv = max(sv, wv)
            sa = max(sa, wa)
            ws = max(ws, max(wv, wa))
            # a cut at the worst point, and a quarter of the stage to either side (the maximum of
            # the next solve moves: these bound it there too)
            for kind in range(2):
                w_ = wv if kind == VELOCITY else wa
                if w_ <= cut_above:
                    continue
                ws_ = wv_s if kind == VELOCITY else wa_s
                lim = (vlim[j] if kind == VELOCITY else alim[j]) * (1.0 - slack)
                for side in range(3):
                    sc = ws_ + (side - 1) * 0.25 * (s1 - s0)
                    if side != 1 and not (s0 < sc < s1):
                        continue
                    if nr >= ncuts_max:
                        break
                    d1, d2 = _derivatives(coef, dt, sc, j)
                    _cut(cuts, nr, sc, sc >= s1, kind, j, d1, d2, 0.0, lim)
                    nr += 1
            # torque at the D + 1 points of the stage
            wt = -1.0
            wt_m = 0
            for m in range(D + 1):
                if 0 < m < D and not have[i]:
                    continue
                sig = (s1 - s0) * m / D
                X = xi + 2.0 * u * sig
                if X < 0.0:
                    X = 0.0
                k = i * D + m
                r = abs(TA[j, k] * u + TB[j, k] * X + TC[j, k]) / tlim[j]
                if r > wt:
                    wt = r
                    wt_m = m
            st = max(st, wt)
            ws = max(ws, wt)
            if wt > cut_above and nr < ncuts_max:
                k = i * D + wt_m
                _cut(cuts, nr, s0 + (s1 - s0) * wt_m / D if wt_m < D else s1, wt_m == D, TORQUE, j, TA[j, k], TB[j, k],
                     TC[j, k], tlim[j] * (1.0 - slack))
                nr += 1
        worst[i] = ws
        stage_r[i, 0] = sv
        stage_r[i, 1] = sa
        stage_r[i, 2] = st
        rv = max(rv, sv)
        ra = max(ra, sa)
        rt = max(rt, st)
    return rv, ra, rt, nr


@njit(cache=True)
def screen(TA, TB, TC, D, grid, sd, uu, tlim, threshold, have, new):
    """Mark (``have``) the stages not yet marked where a torque at either end of the stage exceeds
    ``threshold`` of its limit; their indices go to ``new``. Returns how many."""
    G = grid.shape[0]
    n = TA.shape[0]
    k = 0
    for i in range(G - 1):
        if have[i]:
            continue
        u = uu[i]
        x0 = sd[i] * sd[i]
        x1 = x0 + 2.0 * u * (grid[i + 1] - grid[i])
        if x1 < 0.0:
            x1 = 0.0
        a, b = i * D, (i + 1) * D
        worst = 0.0
        for j in range(n):
            worst = max(worst, abs(TA[j, a] * u + TB[j, a] * x0 + TC[j, a]) / tlim[j])
            worst = max(worst, abs(TA[j, b] * u + TB[j, b] * x1 + TC[j, b]) / tlim[j])
        if worst > threshold:
            have[i] = True
            new[k] = i
            k += 1
    return k


@njit(cache=True)
def _interior_coefficients(coef, dt, grid, D, chain_args, stages, count, T):
    """T[:, :, i D + m] for m = 1 .. D-1 on the given stages (one RNEA sweep for all of them)."""
    n = coef.shape[2]
    B_ = count * (D - 1)
    if B_ == 0:
        return
    s = np.empty(B_)
    b = 0
    for r in range(count):
        i = stages[r]
        for m in range(1, D):
            s[b] = grid[i] + (grid[i + 1] - grid[i]) * m / D
            b += 1
    P = np.empty((3, n, B_))
    _path_at(coef, dt, s, P)
    AT, BT, CT = np.empty((n, B_)), np.empty((n, B_)), np.empty((n, B_))
    Rp, pp, axes, mass, com, inertia, gravity, armature = chain_args
    coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, P[0], P[1], P[2], AT, BT, CT, np.empty((23, B_)),
               np.empty((n, 27, B_)))
    b = 0
    for r in range(count):
        i = stages[r]
        for m in range(1, D):
            k = i * D + m
            for j in range(n):
                T[0, j, k] = AT[j, b]
                T[1, j, k] = BT[j, b]
                T[2, j, k] = CT[j, b]
            b += 1


@njit(cache=True)
def _path_at(coef, dt, s, P):
    """P (3, n, G): q, q', q'' of the spline (coefficients ``coef``, knots dt apart) at positions s."""
    L, n = coef.shape[1], coef.shape[2]
    for g in range(s.shape[0]):
        kk, x = _piece(L, dt, s[g])
        for j in range(n):
            c0, c1, c2, c3 = coef[0, kk, j], coef[1, kk, j], coef[2, kk, j], coef[3, kk, j]
            P[0, j, g] = ((c0 * x + c1) * x + c2) * x + c3
            P[1, j, g] = (3.0 * c0 * x + 2.0 * c1) * x + c2
            P[2, j, g] = 6.0 * c0 * x + 2.0 * c1


@njit(cache=True)
def _refined(grid, worst, above):
    """The grid with the midpoint of every stage whose worst ratio exceeds ``above`` inserted."""
    G = grid.shape[0]
    extra = 0
    for i in range(G - 1):
        if worst[i] > above:
            extra += 1
    out = np.empty(G + extra)
    k = 0
    for i in range(G - 1):
        out[k] = grid[i]
        k += 1
        if worst[i] > above:
            out[k] = 0.5 * (grid[i] + grid[i + 1])
            k += 1
    out[k] = grid[G - 1]
    return out


@njit(cache=True)
def _refine_problem(coef, dt, grid, worst, above, D, chain_args, vlim, alim, tlim, cuts, ncuts, first, T, have, CL, CU,
                    S, cnt, box):
    """``_problem`` on the grid ``_refined`` makes, from the current one, whose lines hold the rows
    of the first ``first`` of the ``ncuts`` cuts: the stages kept whole keep their lines, box and
    torque coefficients at their gridpoints and get the rows of the cuts from ``first`` on; only
    the halves of the split stages are built (one RNEA sweep over the new midpoints) and given
    the rows of all their cuts. The same problem a full build gives (``have`` starts afresh, as
    there), at the cost of the new points.

    Returns (grid, T, have, deltas, CL, CU, S, cnt, box, fits, the new index of each old
    gridpoint, one above the highest stage changed)."""
    n = coef.shape[2]
    G = grid.shape[0]
    new_grid = _refined(grid, worst, above)
    Gn = new_grid.shape[0]
    pos = np.empty(G, dtype=np.int64)  # the new index of each old gridpoint
    k = 0
    nmid = 0
    for i in range(G - 1):
        pos[i] = k
        if worst[i] > above:
            k += 2
            nmid += 1
        else:
            k += 1
    pos[G - 1] = k
    P = np.empty((3, n, Gn))
    _path_at(coef, dt, new_grid, P)
    Tg = np.empty((3, n, Gn))  # torque coefficients at the new gridpoints
    for g in range(G):
        for c in range(3):
            for j in range(n):
                Tg[c, j, pos[g]] = T[c, j, g * D]
    if nmid > 0:
        Pm = np.empty((3, n, nmid))
        b = 0
        for i in range(G - 1):
            if worst[i] > above:
                for c in range(3):
                    for j in range(n):
                        Pm[c, j, b] = P[c, j, pos[i] + 1]
                b += 1
        Am, Bm, Cm = np.empty((n, nmid)), np.empty((n, nmid)), np.empty((n, nmid))
        Rp, pp, axes, mass, com, inertia, gravity, armature = chain_args
        coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, Pm[0], Pm[1], Pm[2], Am, Bm, Cm,
                   np.empty((23, nmid)), np.empty((n, 27, nmid)))
        b = 0
        for i in range(G - 1):
            if worst[i] > above:
                for j in range(n):
                    Tg[0, j, pos[i] + 1] = Am[j, b]
                    Tg[1, j, pos[i] + 1] = Bm[j, b]
                    Tg[2, j, pos[i] + 1] = Cm[j, b]
                b += 1
    deltas = np.empty(Gn - 1)
    for i in range(Gn - 1):
        deltas[i] = new_grid[i + 1] - new_grid[i]
    cap = CL.shape[1]
    Tn = np.zeros((3, n, (Gn - 1) * D + 1))
    CLn, CUn, Sn = np.empty((Gn, cap)), np.empty((Gn, cap)), np.empty((Gn, cap))
    cntn = np.empty(Gn, dtype=np.int64)
    boxn = np.empty((Gn, 2))
    split = np.zeros(Gn, dtype=np.bool_)
    for i in range(G):
        j = pos[i]
        whole = i == G - 1 or worst[i] <= above
        if whole:  # (the last gridpoint's own lines, as _lines builds them, are kept too)
            for c in range(3):
                for jj in range(n):
                    Tn[c, jj, j * D] = T[c, jj, i * D]
            for r in range(cnt[i]):
                CLn[j, r] = CL[i, r]
                CUn[j, r] = CU[i, r]
                Sn[j, r] = S[i, r]
            cntn[j] = cnt[i]
            boxn[j, 0] = box[i, 0]
            boxn[j, 1] = box[i, 1]
        else:
            for c in range(3):
                for jj in range(n):
                    Tn[c, jj, j * D] = Tg[c, jj, j]
                    Tn[c, jj, (j + 1) * D] = Tg[c, jj, j + 1]
            split[j] = True
            split[j + 1] = True
            stage_lines(P[1], P[2], Tg[0], Tg[1], Tg[2], vlim, alim, tlim, deltas, CLn, CUn, Sn, cntn, boxn, j, j + 2)
    rows = np.empty((ncuts, ROW_FIELDS))
    rows_of(cuts, ncuts, new_grid, rows)
    ok = True
    top = 0  # one above the highest stage changed: the controllable sets above it stay
    for i in range(Gn - 1):
        if split[i]:
            top = i + 1
    for r in range(ncuts):
        i = int(rows[r, 0])
        if not split[i] and r < first:
            continue
        top = max(top, i + 1)
        if cntn[i] >= cap:
            ok = False
            break
        c, xlo, xhi = _add_row(rows[r, 1], rows[r, 2], rows[r, 3], rows[r, 4], CLn[i], CUn[i], Sn[i], cntn[i],
                               boxn[i, 0], boxn[i, 1])
        cntn[i] = c
        boxn[i, 0] = xlo
        boxn[i, 1] = xhi
    return new_grid, Tn, np.zeros(Gn - 1, dtype=np.bool_), deltas, CLn, CUn, Sn, cntn, boxn, ok, pos, top


@njit(cache=True)
def _problem(coef, dt, grid, D, chain_args, vlim, alim, tlim, room, cuts, ncuts):
    """Everything the passes need on one grid: path values and torque coefficients at the
    gridpoints (one RNEA sweep), the fine torque array (gridpoint columns filled), the stage lines
    (with the rows of the cuts so far), the x boxes and the stage widths."""
    n = coef.shape[2]
    G = grid.shape[0]
    P = np.empty((3, n, G))
    _path_at(coef, dt, grid, P)
    Tg = np.empty((3, n, G))
    Rp, pp, axes, mass, com, inertia, gravity, armature = chain_args
    coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, P[0], P[1], P[2], Tg[0], Tg[1], Tg[2],
               np.empty((23, G)), np.empty((n, 27, G)))
    T = np.zeros((3, n, (G - 1) * D + 1))
    for c in range(3):
        for j in range(n):
            for g in range(G):
                T[c, j, g * D] = Tg[c, j, g]
    deltas = np.empty(G - 1)
    for i in range(G - 1):
        deltas[i] = grid[i + 1] - grid[i]
    cap = 4 * n + room
    CL = np.empty((G, cap))
    CU = np.empty((G, cap))
    S = np.empty((G, cap))
    cnt = np.empty(G, dtype=np.int64)
    box = np.empty((G, 2))
    _lines(P[1], P[2], Tg[0], Tg[1], Tg[2], vlim, alim, tlim, deltas, CL, CU, S, cnt, box)
    rows = np.empty((ncuts, ROW_FIELDS))
    rows_of(cuts, ncuts, grid, rows)
    ok = _add_rows(rows, ncuts, CL, CU, S, cnt, box)
    return T, deltas, CL, CU, S, cnt, box, ok


@njit(cache=True)
def _add_rows(rows, count, CL, CU, S, cnt, box):
    """Append rows to their stages' lines; False when a stage is out of room."""
    cap = CL.shape[1]
    for r in range(count):
        i = int(rows[r, 0])
        if cnt[i] >= cap:
            return False
        c, xlo, xhi = _add_row(rows[r, 1], rows[r, 2], rows[r, 3], rows[r, 4], CL[i], CU[i], S[i], cnt[i], box[i, 0],
                               box[i, 1])
        cnt[i] = c
        box[i, 0] = xlo
        box[i, 1] = xhi
    return True


@njit(cache=True)
def certify(coef, dt, grid0, D, chain_args, vlim, alim, tlim, Kend_lo, Kend_hi, x0, max_solves, tol, cut_above, slack,
            screen_above, refine_above, max_points, room, with_nominal, slow_entry, entry):
    """One chunk, whole, on the spline with coefficients ``coef`` (4, L, n): solve on ``grid0``,
    check exactly, then either split the stages over ``refine_above`` (a discretisation effect;
    while the grid has fewer than ``max_points`` points; and, halfway through the solves, every
    stage still over the limits) or add the violated points as rows; solve again.

    ``slow_entry``: when the start ``x0`` is not controllable and the chunk's nominal timing
    exceeds the limits, the loop goes on from the top of K0 instead (a lower start velocity; see
    ``enter_slower``), keeping its grid and rows; ``max_solves`` more solves are allowed from there.
    ``entry`` (4,) receives (the last x0 entered at, K0 and rows at the refusal; NaN where none).

    Returns (status, solves, cuts, grid, K, xs, sd, t, u, ratios (3,), nominal ratios (3,); NaN
    unless ``with_nominal``, and for a certified plan shorter than the nominal timing; for an
    entered chunk those of the refusal)."""
    grid = grid0.copy()
    ncap = MAX_CUTS
    cuts = np.empty((ncap, CUT_FIELDS))
    ncuts = 0
    T, deltas, CL, CU, S, cnt, box, fits = _problem(coef, dt, grid, D, chain_args, vlim, alim, tlim, room, cuts, 0)
    G = grid.shape[0]
    have = np.zeros(G - 1, dtype=np.bool_)
    K = np.empty((G, 2))
    K[G - 1, 0] = Kend_lo
    K[G - 1, 1] = Kend_hi
    top = G - 1  # the sets K[top:] are those of the problem as it stands (only the stages below changed)
    xs, sd, t, u = np.empty(G), np.empty(G), np.empty(G), np.empty(G - 1)
    # the last check on this grid: stages whose law and screening are unchanged since, and that
    # were within the limits, are not checked again
    checked = False
    prev_sd, prev_have, prev_worst = np.empty(G), np.zeros(G - 1, dtype=np.bool_), np.empty(G - 1)
    stage_r, skip = np.empty((G - 1, 3)), np.zeros(G - 1, dtype=np.bool_)
    ratios = np.full(3, np.inf)
    nominal = np.full(3, np.nan)
    entry[:] = np.nan
    entries = 0
    status = NOT_CERTIFIED
    solves = 0
    limit = max_solves
    while solves < limit:
        solves += 1
        backward_below(CL, CU, S, cnt, box, deltas, K, top)
        bad = False
        for g in range(G):
            if np.isnan(K[g, 0]) or np.isnan(K[g, 1]):
                bad = True
        if bad:
            status = NOT_CONTROLLABLE
            break
        if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
            status = START_NOT_CONTROLLABLE
            if not slow_entry:
                break
            if entries == 0:
                _nominal_ratios(T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, screen_above, nominal)
                entry[1], entry[2], entry[3] = K[0, 0], K[0, 1], ncuts
            x_in = enter_slower(x0, K[0, 0], K[0, 1], max(nominal[0], max(nominal[1], nominal[2])), tol, entries)
            if np.isnan(x_in):
                break
            if entries == 0:
                limit = solves - 1 + max_solves
            entries += 1
            x0 = x_in
            entry[0] = x0
            status = NOT_CERTIFIED
        forward(CL, CU, S, cnt, box, deltas, K, x0, xs)
        bad = False
        for g in range(G):
            if np.isnan(xs[g]):
                bad = True
        if bad:
            status = FORWARD_FAILED
            break
        _time_law(grid, xs, sd, t, u)
        if not np.isfinite(t[G - 1]):
            status = STALLS
            break
        new = np.empty(G, dtype=np.int64)
        k = screen(T[0], T[1], T[2], D, grid, sd, u, tlim, screen_above, have, new)
        _interior_coefficients(coef, dt, grid, D, chain_args, new, k, T)
        worst = np.empty(G - 1)
        room_left = ncap - ncuts
        for i in range(G - 1):
            skip[i] = (checked and sd[i] == prev_sd[i] and sd[i + 1] == prev_sd[i + 1] and have[i] == prev_have[i]
                       and prev_worst[i] <= cut_above)
        rv, ra, rt, nr = check_plan(coef, dt, grid, sd, u, D, T[0], T[1], T[2], have, vlim, alim, tlim, cut_above, slack,
                                    cuts[ncuts:], room_left, worst, skip, stage_r)
        checked = True
        prev_sd[:] = sd
        prev_have[:] = have
        prev_worst[:] = worst
        ratios[0], ratios[1], ratios[2] = rv, ra, rt
        if max(rv, max(ra, rt)) <= 1.0 + tol:
            status = CERTIFIED
            break
        if nr == room_left:
            break  # out of room for cuts
        first = ncuts
        ncuts += nr
        if solves == max_solves:
            break
        above = refine_above if solves != max_solves // 2 else 1.0 + tol
        split = 0
        for i in range(G - 1):
            if worst[i] > above:
                split += 1
        if split > 0 and G + split <= max_points:
            grid, T, have, deltas, CL, CU, S, cnt, box, fits, pos, top = _refine_problem(
                coef, dt, grid, worst, above, D, chain_args, vlim, alim, tlim, cuts, ncuts, first, T, have, CL, CU, S, cnt,
                box)
            K_old = K
            G = grid.shape[0]
            K = np.empty((G, 2))
            for g in range(K_old.shape[0]):
                if pos[g] >= top:
                    K[pos[g], 0] = K_old[g, 0]
                    K[pos[g], 1] = K_old[g, 1]
            xs, sd, t, u = np.empty(G), np.empty(G), np.empty(G), np.empty(G - 1)
            checked = False
            prev_sd, prev_have, prev_worst = np.empty(G), np.zeros(G - 1, dtype=np.bool_), np.empty(G - 1)
            stage_r, skip = np.empty((G - 1, 3)), np.zeros(G - 1, dtype=np.bool_)
        else:
            rows = np.empty((nr, ROW_FIELDS))
            rows_of(cuts[first:], nr, grid, rows)
            fits = _add_rows(rows, nr, CL, CU, S, cnt, box)
            top = 0
            for r in range(nr):
                top = max(top, int(rows[r, 0]) + 1)
        if not fits:
            break
    # (not for a certified plan shorter than the nominal timing: nothing asks for it; see
    # certification.needs_nominal)
    if with_nominal and np.isnan(nominal[0]) and not (status == CERTIFIED and t[G - 1] < grid[G - 1]):
        _nominal_ratios(T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, screen_above, nominal)
    return status, solves, ncuts, grid, K, xs, sd, t, u, ratios, nominal


MAX_ENTRIES = 4  # lower entries tried (rows found after an entry can shrink K0 below it)


@njit(cache=True)
def enter_slower(x0, k0_lo, k0_hi, nominal_max, tol, entries):
    """The start sdot_0^2 to try instead of ``x0``, which is not in K0 = [k0_lo, k0_hi] (both
    solvers' loops use this rule); NaN for none. The first time (``entries`` 0) only when the
    chunk's nominal timing exceeds the limits (``nominal_max`` > 1 + tol; else it is the safe
    fallback) and K0 is a proper interval below x0: just under its top. Later (rows found since
    shrank K0 below the entry) 2 % under the new top, up to MAX_ENTRIES times."""
    if not (np.isfinite(k0_lo) and np.isfinite(k0_hi)) or k0_hi <= max(k0_lo, 0.0) or k0_hi >= x0:
        return np.nan
    if entries == 0:
        if nominal_max <= 1.0 + tol:
            return np.nan
        return k0_hi * (1.0 - 1e-6)
    if entries >= MAX_ENTRIES:
        return np.nan
    return k0_hi * 0.98


@njit(cache=True)
def _nominal_ratios(T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, screen_above, out):
    """The check of the chunk at its own rate (sdot = 1 everywhere) on the same points."""
    G = grid.shape[0]
    sd = np.ones(G)
    u = np.zeros(G - 1)
    new = np.empty(G, dtype=np.int64)
    k = screen(T[0], T[1], T[2], D, grid, sd, u, tlim, screen_above, have, new)
    _interior_coefficients(coef, dt, grid, D, chain_args, new, k, T)
    cuts = np.empty((1, CUT_FIELDS))
    rv, ra, rt, _ = check_plan(coef, dt, grid, sd, u, D, T[0], T[1], T[2], have, vlim, alim, tlim, np.inf, 0.0, cuts, 0,
                               np.empty(G - 1), np.zeros(G - 1, dtype=np.bool_), np.empty((G - 1, 3)))
    out[0], out[1], out[2] = rv, ra, rt


@njit(cache=True, nogil=True)
def certify_batch(coef_map, Ys, dt, grid0, D, chain_args, vlim, alim, tlim, Kend_lo, Kend_hi, x0, max_solves, tol,
                  cut_above, slack, screen_above, refine_above, max_points, room, status, duration, k0):
    """N candidates (N, m, n) sharing (L, dt, grid): the certified duration of each (inf unless
    certified), its status and K0, into the terminal set [Kend_lo, Kend_hi]. Runs without the GIL."""
    n = Ys.shape[2]
    coef = np.empty((4, coef_map.shape[1], n))
    entry = np.empty(4)
    for c in range(Ys.shape[0]):
        path_coefficients(coef_map, Ys[c], coef)
        st, _, _, grid, K, _, _, t, _, _, _ = certify(coef, dt, grid0, D, chain_args, vlim, alim, tlim, Kend_lo, Kend_hi, x0,
                                                      max_solves, tol, cut_above, slack, screen_above, refine_above,
                                                      max_points, room, False, False, entry)
        status[c] = st
        k0[c, 0] = K[0, 0]
        k0[c, 1] = K[0, 1]
        duration[c] = t[grid.shape[0] - 1] if st == CERTIFIED else np.inf
