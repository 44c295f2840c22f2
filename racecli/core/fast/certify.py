"""Certifying a TOPP-RA plan between gridpoints: an exact check and cutting planes.

Along a stage ``[s_i, s_i+1]`` the time law holds ``sddot = u_i`` constant, so the squared path
velocity is linear in ``s``: ``x(s) = x_i + 2 u_i (s - s_i)``. On a cubic-spline path that makes

* the joint acceleration ``q''(s) x(s) + q'(s) u_i`` a quadratic in ``s`` on each knot interval:
  its largest magnitude is at an end or at the vertex, found exactly;
* the joint velocity ``q'(s) sqrt(x(s))`` extreme only at an end or where the acceleration is zero
  (roots of that quadratic), found exactly;
* the torque ``A(s) u_i + B(s) x(s) + C(s)`` (``A = M q'``, ``B = M q'' + q'^T C q'``, ``C = g``:
  the coefficients depend on the path only) checked at ``D + 1`` points per stage whose
  coefficients depend on the path only, so they are computed once per chunk: at the gridpoints
  for every stage, inside a stage once a torque at either of its ends exceeds ``SCREEN`` of its
  limit (below that, the stage's two ends are checked).

Each of these quantities, at any point ``s_i + sigma`` inside stage ``i``, is *linear* in the
stage's variables ``(u_i, x_i)``: ``velocity^2 = q'^2 x_i + 2 sigma q'^2 u_i``, ``acceleration =
(q' + 2 sigma q'') u_i + q'' x_i``, ``torque = (A + 2 sigma B) u_i + B x_i + C``. So where the
check finds a limit exceeded, that point becomes one more exact constraint row of its stage (a
cutting plane) and the problem is solved again with it: the solution then honours the limit at
that point exactly, and nothing else is tightened (no slower plan elsewhere on the chunk).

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
from racecli.core.fast.topp import _add_row, _lines, _time_law, backward, forward

ROW_FIELDS = 5  # a row: (stage, a, b, lo, hi) meaning lo <= a u + b x <= hi at that stage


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
def _eval_piece(c0, c1, c2, xl, X0, u):
    """(q', q'', x(s), joint velocity, joint acceleration) at local offset xl on a knot interval."""
    d1 = (3.0 * c0 * xl + 2.0 * c1) * xl + c2
    d2 = 6.0 * c0 * xl + 2.0 * c1
    X = X0 + 2.0 * u * xl
    if X < 0.0:
        X = 0.0
    return d1, d2, X, d1 * np.sqrt(X), d2 * X + d1 * u


@njit(cache=True)
def check_plan(coef, dt, grid, sd, uu, D, TA, TB, TC, have, vlim, alim, tlim, cut_above, slack, rows, nrows_max):
    """Exact velocity and acceleration maxima and torques at D + 1 points per stage of the time law
    (gridpoints ``grid``, path velocities ``sd``, per-stage ``uu``) on the path with spline
    coefficients ``coef`` (4, L, n) (knots ``dt`` apart). TA, TB, TC (n, (G-1) D + 1): the torque
    coefficients at ``s_i + (s_i+1 - s_i) m / D``; on a stage whose ``have`` is False only its two
    ends are checked (``screen``: its torques are far below the limits).

    Returns (velocity ratio, acceleration ratio, torque ratio, rows written). For every stage,
    joint and kind whose worst ratio exceeds ``cut_above``, one row (stage, a, b, lo, hi) at that
    worst point, with the limit times (1 - slack), goes into ``rows`` (up to ``nrows_max``)."""
    L = coef.shape[1]
    n = coef.shape[2]
    G = grid.shape[0]
    rv = 0.0
    ra = 0.0
    rt = 0.0
    nr = 0
    cand = np.empty(5)
    for i in range(G - 1):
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
        for j in range(n):
            wv = -1.0
            wv_s = s0
            wv_d1 = 0.0
            wa = -1.0
            wa_s = s0
            wa_d1 = 0.0
            wa_d2 = 0.0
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
                        wv_d1 = d1
                    r = abs(qdd) / alim[j]
                    if r > wa:
                        wa = r
                        wa_s = base + xl
                        wa_d1 = d1
                        wa_d2 = d2
            rv = max(rv, wv)
            ra = max(ra, wa)
            if wv > cut_above and nr < nrows_max:
                sig = wv_s - s0
                lim = vlim[j] * (1.0 - slack)
                q2 = wv_d1 * wv_d1
                rows[nr, 0] = i
                rows[nr, 1] = 2.0 * sig * q2
                rows[nr, 2] = q2
                rows[nr, 3] = -lim * lim
                rows[nr, 4] = lim * lim
                nr += 1
            if wa > cut_above and nr < nrows_max:
                sig = wa_s - s0
                lim = alim[j] * (1.0 - slack)
                rows[nr, 0] = i
                rows[nr, 1] = wa_d1 + 2.0 * sig * wa_d2
                rows[nr, 2] = wa_d2
                rows[nr, 3] = -lim
                rows[nr, 4] = lim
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
            rt = max(rt, wt)
            if wt > cut_above and nr < nrows_max:
                sig = (s1 - s0) * wt_m / D
                k = i * D + wt_m
                lim = tlim[j] * (1.0 - slack)
                rows[nr, 0] = i
                rows[nr, 1] = TA[j, k] + 2.0 * sig * TB[j, k]
                rows[nr, 2] = TB[j, k]
                rows[nr, 3] = -lim - TC[j, k]
                rows[nr, 4] = lim - TC[j, k]
                nr += 1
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
    L, n = coef.shape[1], coef.shape[2]
    B_ = count * (D - 1)
    if B_ == 0:
        return
    qT, dqT, ddqT = np.empty((n, B_)), np.empty((n, B_)), np.empty((n, B_))
    AT, BT, CT = np.empty((n, B_)), np.empty((n, B_)), np.empty((n, B_))
    b = 0
    for r in range(count):
        i = stages[r]
        for m in range(1, D):
            s = grid[i] + (grid[i + 1] - grid[i]) * m / D
            kk = int(s / dt)
            if kk > L - 1:
                kk = L - 1
            x = s - kk * dt
            for j in range(n):
                c0, c1, c2, c3 = coef[0, kk, j], coef[1, kk, j], coef[2, kk, j], coef[3, kk, j]
                qT[j, b] = ((c0 * x + c1) * x + c2) * x + c3
                dqT[j, b] = (3.0 * c0 * x + 2.0 * c1) * x + c2
                ddqT[j, b] = 6.0 * c0 * x + 2.0 * c1
            b += 1
    Rp, pp, axes, mass, com, inertia, gravity, armature = chain_args
    coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, qT, dqT, ddqT, AT, BT, CT, np.empty((23, B_)),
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
def _certify_prepared(P, T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, deltas, Kend_lo, Kend_hi, x0,
                      max_iter, tol, cut_above, slack, screen_above, room, K, xs, sd, t, u, ratios, info):
    """The loop on a prepared chunk (P path values at the gridpoints, T torque coefficients at the
    fine points, those inside a stage filled once the stage is screened in): solve, check exactly,
    add the violated points as rows, solve again."""
    n = P.shape[1]
    G = grid.shape[0]
    cap = 4 * n + room
    CL = np.empty((G, cap))
    CU = np.empty((G, cap))
    S = np.empty((G, cap))
    cnt = np.empty(G, dtype=np.int64)
    box = np.empty((G, 2))
    _lines(P[1], P[2], np.ascontiguousarray(T[0][:, ::D]), np.ascontiguousarray(T[1][:, ::D]),
           np.ascontiguousarray(T[2][:, ::D]), vlim, alim, tlim, deltas, CL, CU, S, cnt, box)
    rows = np.empty((3 * n * (G - 1), ROW_FIELDS))
    new = np.empty(G, dtype=np.int64)
    status = NOT_CERTIFIED
    total = 0
    it = 0
    ratios[:] = np.inf
    while it < max_iter:
        it += 1
        backward(CL, CU, S, cnt, box, deltas, Kend_lo, Kend_hi, K)
        bad = False
        for g in range(G):
            if np.isnan(K[g, 0]) or np.isnan(K[g, 1]):
                bad = True
        if bad:
            status = NOT_CONTROLLABLE
            break
        if not (K[0, 0] - 1e-9 <= x0 <= K[0, 1] + 1e-9):
            status = START_NOT_CONTROLLABLE
            break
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
        k = screen(T[0], T[1], T[2], D, grid, sd, u, tlim, screen_above, have, new)
        _interior_coefficients(coef, dt, grid, D, chain_args, new, k, T)
        rv, ra, rt, nr = check_plan(coef, dt, grid, sd, u, D, T[0], T[1], T[2], have, vlim, alim, tlim, cut_above,
                                    slack, rows, rows.shape[0])
        ratios[0], ratios[1], ratios[2] = rv, ra, rt
        if max(rv, max(ra, rt)) <= 1.0 + tol:
            status = CERTIFIED
            break
        full = False
        for r in range(nr):
            i = int(rows[r, 0])
            if cnt[i] >= cap:
                full = True
                break
            c, xlo, xhi = _add_row(rows[r, 1], rows[r, 2], rows[r, 3], rows[r, 4], CL[i], CU[i], S[i], cnt[i],
                                   box[i, 0], box[i, 1])
            cnt[i] = c
            box[i, 0] = xlo
            box[i, 1] = xhi
            total += 1
        if full:
            break
    info[0] = status
    info[1] = it
    info[2] = total


@njit(cache=True)
def _nominal_ratios(T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, screen_above, out):
    """The check of the chunk at its own rate (sdot = 1 everywhere) on the same points."""
    G = grid.shape[0]
    sd = np.ones(G)
    u = np.zeros(G - 1)
    new = np.empty(G, dtype=np.int64)
    k = screen(T[0], T[1], T[2], D, grid, sd, u, tlim, screen_above, have, new)
    _interior_coefficients(coef, dt, grid, D, chain_args, new, k, T)
    rows = np.empty((1, ROW_FIELDS))
    rv, ra, rt, _ = check_plan(coef, dt, grid, sd, u, D, T[0], T[1], T[2], have, vlim, alim, tlim, np.inf, 0.0, rows,
                               0)
    out[0], out[1], out[2] = rv, ra, rt


@njit(cache=True)
def certify(ET, coef_map, Y, chain_args, dt, D, vlim, alim, tlim, grid, deltas, Kend_lo, Kend_hi, x0, max_iter,
            tol, cut_above, slack, screen_above, room, K, xs, sd, t, u, ratios, nominal, info):
    """One chunk, whole: path values and torque coefficients at the gridpoints (the linear maps ET
    (3, m, G) applied to Y (m, n), one RNEA sweep), the certification loop, and the nominal
    timing's check (``nominal``). ``info`` = (status, solves, rows added)."""
    m, n = Y.shape
    G = ET.shape[2]
    P = np.empty((3, n, G))
    Tg = np.empty((3, n, G))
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
    coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, P[0], P[1], P[2], Tg[0], Tg[1], Tg[2],
               np.empty((23, G)), np.empty((n, 27, G)))
    T = np.zeros((3, n, (G - 1) * D + 1))
    for c in range(3):
        for j in range(n):
            for g in range(G):
                T[c, j, g * D] = Tg[c, j, g]
    have = np.zeros(G - 1, dtype=np.bool_)
    coef = np.empty((4, coef_map.shape[1], n))
    path_coefficients(coef_map, Y, coef)
    _certify_prepared(P, T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, deltas, Kend_lo, Kend_hi, x0,
                      max_iter, tol, cut_above, slack, screen_above, room, K, xs, sd, t, u, ratios, info)
    _nominal_ratios(T, have, coef, dt, D, chain_args, vlim, alim, tlim, grid, screen_above, nominal)


@njit(cache=True)
def certify_batch(ET, coef_map, Ys, chain_args, dt, D, vlim, alim, tlim, grid, deltas, x0, max_iter, tol, cut_above,
                  slack, screen_above, room, status, duration, k0):
    """N candidates (N, m, n) sharing (L, dt, G): the certified duration of each (inf unless
    certified), its status and K0, into the terminal set [0, 1]."""
    G = grid.shape[0]
    K = np.empty((G, 2))
    xs, sd, t, u = np.empty(G), np.empty(G), np.empty(G), np.empty(G - 1)
    ratios, nominal = np.empty(3), np.empty(3)
    info = np.empty(3, dtype=np.int64)
    for c in range(Ys.shape[0]):
        certify(ET, coef_map, Ys[c], chain_args, dt, D, vlim, alim, tlim, grid, deltas, 0.0, 1.0, x0, max_iter, tol,
                cut_above, slack, screen_above, room, K, xs, sd, t, u, ratios, nominal, info)
        status[c] = info[0]
        k0[c, 0] = K[0, 0]
        k0[c, 1] = K[0, 1]
        duration[c] = t[G - 1] if info[0] == CERTIFIED else np.inf
