"""A compiled serial-chain RNEA built from a pinocchio model, validated against pinocchio.rnea.

One sweep (``coeffs_soa``) computes three channels for G states at once, gridpoints innermost:
M q', M q'' + C(q, q') q' and g(q); inverse dynamics is the sum of the last two.

Supports chains of 1-DoF revolute joints (RX/RY/RZ and unaligned revolute) whose parent is the
previous joint; anything else makes ``compile_rnea`` return None and the caller uses pinocchio.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class CompiledChain:
    """The model's arrays for the compiled RNEA."""

    def __init__(self, Rp, pp, axes, mass, com, inertia, gravity, armature):
        self.args = (Rp, pp, axes, mass, com, inertia, gravity, armature)

    def _sweep(self, qs, dqs, ddqs):
        G, n = qs.shape
        qT, dqT, ddqT = (np.ascontiguousarray(np.asarray(a, float).T) for a in (qs, dqs, ddqs))
        AT, BT, CT = np.empty((n, G)), np.empty((n, G)), np.empty((n, G))
        coeffs_soa(*self.args, qT, dqT, ddqT, AT, BT, CT, np.empty((23, G)), np.empty((n, 27, G)))
        return AT.T, BT.T, CT.T

    def coefficients(self, qs, dqs, ddqs):
        """(A, B, C), each (G, n): a = M q', b = M q'' + q'^T C q', c = g(q) at G states."""
        return self._sweep(qs, dqs, ddqs)

    def torques(self, q, qd, qdd):
        """Inverse dynamics M qdd + C(q, qd) qd + g at K states (K, n): channels b + c of the sweep."""
        _, B, C = self._sweep(np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(qdd))
        return B + C

    def rnea(self, q, qd, qdd):
        return self.torques(q, qd, qdd)[0]


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def compile_rnea(model, n_checks: int = 20, tol: float = 1e-10) -> CompiledChain | None:
    """Build the compiled chain; None (use pinocchio) when unsupported or not equal to pin.rnea."""
    import pinocchio as pin

    if model.nv != model.nq:
        return None
    n = model.nq
    Rp, pp, axes = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
    mass, com, inertia = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(1, model.njoints):
        j = model.joints[i]
        if model.parents[i] != i - 1:
            return None
        name = j.shortname()
        if name in _AXES:
            axes[i - 1] = _AXES[name]
        elif name == "JointModelRevoluteUnaligned":
            axes[i - 1] = np.asarray(j.extract().axis, dtype=float)
        else:
            return None
        M = model.jointPlacements[i]
        Rp[i - 1] = M.rotation
        pp[i - 1] = M.translation
        Y = model.inertias[i]
        mass[i - 1] = Y.mass
        com[i - 1] = Y.lever
        inertia[i - 1] = Y.inertia  # about the centre of mass
    chain = CompiledChain(Rp, pp, axes, mass, com, inertia, np.asarray(model.gravity.linear, dtype=float).copy(),
                          np.asarray(model.armature, dtype=float).copy())
    data = model.createData()
    rng = np.random.default_rng(12345)
    for _ in range(n_checks):
        q, qd, qdd = rng.uniform(-2, 2, (3, n))
        ref = pin.rnea(model, data, q, qd, qdd)
        if not np.allclose(chain.rnea(q, qd, qdd), ref, rtol=0, atol=tol * max(1.0, np.abs(ref).max())):
            return None
    # the fused three-channel sweep the solver uses, against pinocchio's own RNEA calls
    qs, dqs, ddqs = rng.uniform(-2, 2, (3, n_checks, n))
    A, B, C = chain.coefficients(qs, dqs, ddqs)
    zero = np.zeros(n)
    for k in range(n_checks):
        g = pin.rnea(model, data, qs[k], zero, zero)
        refs = (pin.rnea(model, data, qs[k], zero, dqs[k]) - g, pin.rnea(model, data, qs[k], dqs[k], ddqs[k]) - g, g)
        for got, ref in zip((A[k], B[k], C[k]), refs):
            if not np.allclose(got, ref, rtol=0, atol=tol * max(1.0, np.abs(ref).max())):
                return None
    return chain


@njit(cache=True, fastmath=True)
def coeffs_soa(Rp, pp, axes, mass, com, inertia, gravity, armature, qT, dqT, ddqT, AT, BT, CT, ST, WT):
    """Three RNEA channels sharing the joint transforms, for all G states at once, gridpoints
    innermost: a = M(q) q' (v = 0), b = M(q) q'' + C(q, q') q' (no gravity), c = g(q).
    M includes the joints' armature (reflected rotor inertia), as pinocchio's does.

    qT, dqT, ddqT, AT, BT, CT: (n, G); ST: (23, G) the parent body's motion per channel plus sin/cos;
    WT: (n, 27, G) rotations and the three force channels per body."""
    n, G = qT.shape
    g0, g1, g2 = -gravity[0], -gravity[1], -gravity[2]
    for k in range(21):
        for g in range(G):
            ST[k, g] = 0.0
    for g in range(G):
        ST[18, g] = g0
        ST[19, g] = g1
        ST[20, g] = g2
    for i in range(n):
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        P00, P01, P02 = Rp[i, 0, 0], Rp[i, 0, 1], Rp[i, 0, 2]
        P10, P11, P12 = Rp[i, 1, 0], Rp[i, 1, 1], Rp[i, 1, 2]
        P20, P21, P22 = Rp[i, 2, 0], Rp[i, 2, 1], Rp[i, 2, 2]
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        m = mass[i]
        gx, gy, gz = com[i, 0], com[i, 1], com[i, 2]
        I00, I01, I02 = inertia[i, 0, 0], inertia[i, 0, 1], inertia[i, 0, 2]
        I10, I11, I12 = inertia[i, 1, 0], inertia[i, 1, 1], inertia[i, 1, 2]
        I20, I21, I22 = inertia[i, 2, 0], inertia[i, 2, 1], inertia[i, 2, 2]
        for g in range(G):
            ST[21, g] = np.cos(qT[i, g])
            ST[22, g] = np.sin(qT[i, g])
        about_z = x == 0.0 and y == 0.0 and z == 1.0  # pinocchio's RZ joints: P Rz(q) in 12 flops
        for g in range(G):
            c = ST[21, g]
            s = ST[22, g]
            if about_z:
                r00, r01, r02 = P00 * c + P01 * s, P01 * c - P00 * s, P02
                r10, r11, r12 = P10 * c + P11 * s, P11 * c - P10 * s, P12
                r20, r21, r22 = P20 * c + P21 * s, P21 * c - P20 * s, P22
            else:
                C1 = 1.0 - c
                j00 = c + x * x * C1
                j01 = x * y * C1 - z * s
                j02 = x * z * C1 + y * s
                j10 = y * x * C1 + z * s
                j11 = c + y * y * C1
                j12 = y * z * C1 - x * s
                j20 = z * x * C1 - y * s
                j21 = z * y * C1 + x * s
                j22 = c + z * z * C1
                r00 = P00 * j00 + P01 * j10 + P02 * j20
                r01 = P00 * j01 + P01 * j11 + P02 * j21
                r02 = P00 * j02 + P01 * j12 + P02 * j22
                r10 = P10 * j00 + P11 * j10 + P12 * j20
                r11 = P10 * j01 + P11 * j11 + P12 * j21
                r12 = P10 * j02 + P11 * j12 + P12 * j22
                r20 = P20 * j00 + P21 * j10 + P22 * j20
                r21 = P20 * j01 + P21 * j11 + P22 * j21
                r22 = P20 * j02 + P21 * j12 + P22 * j22
            WT[i, 0, g], WT[i, 1, g], WT[i, 2, g] = r00, r01, r02
            WT[i, 3, g], WT[i, 4, g], WT[i, 5, g] = r10, r11, r12
            WT[i, 6, g], WT[i, 7, g], WT[i, 8, g] = r20, r21, r22
            dqi = dqT[i, g]
            ddqi = ddqT[i, g]
            # ---- channel c (gravity only)
            tx, ty, tz = ST[18, g], ST[19, g], ST[20, g]
            clx = r00 * tx + r10 * ty + r20 * tz
            cly = r01 * tx + r11 * ty + r21 * tz
            clz = r02 * tx + r12 * ty + r22 * tz
            ST[18, g], ST[19, g], ST[20, g] = clx, cly, clz
            fx, fy, fz = m * clx, m * cly, m * clz
            WT[i, 9, g], WT[i, 10, g], WT[i, 11, g] = fx, fy, fz
            WT[i, 12, g] = gy * fz - gz * fy
            WT[i, 13, g] = gz * fx - gx * fz
            WT[i, 14, g] = gx * fy - gy * fx
            # ---- channel a (v = 0, acceleration q', no gravity)
            aalx, aaly, aalz, aawx, aawy, aawz = ST[0, g], ST[1, g], ST[2, g], ST[3, g], ST[4, g], ST[5, g]
            tx = aalx - (py * aawz - pz * aawy)
            ty = aaly - (pz * aawx - px * aawz)
            tz = aalz - (px * aawy - py * aawx)
            alx = r00 * tx + r10 * ty + r20 * tz
            aly = r01 * tx + r11 * ty + r21 * tz
            alz = r02 * tx + r12 * ty + r22 * tz
            awx = r00 * aawx + r10 * aawy + r20 * aawz + x * dqi
            awy = r01 * aawx + r11 * aawy + r21 * aawz + y * dqi
            awz = r02 * aawx + r12 * aawy + r22 * aawz + z * dqi
            ST[0, g], ST[1, g], ST[2, g], ST[3, g], ST[4, g], ST[5, g] = alx, aly, alz, awx, awy, awz
            flx = m * (alx - (gy * awz - gz * awy))
            fly = m * (aly - (gz * awx - gx * awz))
            flz = m * (alz - (gx * awy - gy * awx))
            WT[i, 15, g], WT[i, 16, g], WT[i, 17, g] = flx, fly, flz
            WT[i, 18, g] = I00 * awx + I01 * awy + I02 * awz + (gy * flz - gz * fly)
            WT[i, 19, g] = I10 * awx + I11 * awy + I12 * awz + (gz * flx - gx * flz)
            WT[i, 20, g] = I20 * awx + I21 * awy + I22 * awz + (gx * fly - gy * flx)
            # ---- channel b (v = q', acceleration q'', no gravity)
            bvlx, bvly, bvlz, bvwx, bvwy, bvwz = ST[6, g], ST[7, g], ST[8, g], ST[9, g], ST[10, g], ST[11, g]
            balx, baly, balz, bawx, bawy, bawz = ST[12, g], ST[13, g], ST[14, g], ST[15, g], ST[16, g], ST[17, g]
            tx = bvlx - (py * bvwz - pz * bvwy)
            ty = bvly - (pz * bvwx - px * bvwz)
            tz = bvlz - (px * bvwy - py * bvwx)
            vx = r00 * tx + r10 * ty + r20 * tz
            vy = r01 * tx + r11 * ty + r21 * tz
            vz = r02 * tx + r12 * ty + r22 * tz
            wx = r00 * bvwx + r10 * bvwy + r20 * bvwz
            wy = r01 * bvwx + r11 * bvwy + r21 * bvwz
            wz = r02 * bvwx + r12 * bvwy + r22 * bvwz
            tx = balx - (py * bawz - pz * bawy)
            ty = baly - (pz * bawx - px * bawz)
            tz = balz - (px * bawy - py * bawx)
            alx = r00 * tx + r10 * ty + r20 * tz
            aly = r01 * tx + r11 * ty + r21 * tz
            alz = r02 * tx + r12 * ty + r22 * tz
            awx = r00 * bawx + r10 * bawy + r20 * bawz
            awy = r01 * bawx + r11 * bawy + r21 * bawz
            awz = r02 * bawx + r12 * bawy + r22 * bawz
            sjx, sjy, sjz = x * dqi, y * dqi, z * dqi
            wx, wy, wz = wx + sjx, wy + sjy, wz + sjz
            awx = awx + x * ddqi + (wy * sjz - wz * sjy)
            awy = awy + y * ddqi + (wz * sjx - wx * sjz)
            awz = awz + z * ddqi + (wx * sjy - wy * sjx)
            alx = alx + (vy * sjz - vz * sjy)
            aly = aly + (vz * sjx - vx * sjz)
            alz = alz + (vx * sjy - vy * sjx)
            ST[6, g], ST[7, g], ST[8, g], ST[9, g], ST[10, g], ST[11, g] = vx, vy, vz, wx, wy, wz
            ST[12, g], ST[13, g], ST[14, g], ST[15, g], ST[16, g], ST[17, g] = alx, aly, alz, awx, awy, awz
            ivlx = m * (vx - (gy * wz - gz * wy))
            ivly = m * (vy - (gz * wx - gx * wz))
            ivlz = m * (vz - (gx * wy - gy * wx))
            ivnx = I00 * wx + I01 * wy + I02 * wz + (gy * ivlz - gz * ivly)
            ivny = I10 * wx + I11 * wy + I12 * wz + (gz * ivlx - gx * ivlz)
            ivnz = I20 * wx + I21 * wy + I22 * wz + (gx * ivly - gy * ivlx)
            ialx = m * (alx - (gy * awz - gz * awy))
            ialy = m * (aly - (gz * awx - gx * awz))
            ialz = m * (alz - (gx * awy - gy * awx))
            ianx = I00 * awx + I01 * awy + I02 * awz + (gy * ialz - gz * ialy)
            iany = I10 * awx + I11 * awy + I12 * awz + (gz * ialx - gx * ialz)
            ianz = I20 * awx + I21 * awy + I22 * awz + (gx * ialy - gy * ialx)
            WT[i, 21, g] = ialx + (wy * ivlz - wz * ivly)
            WT[i, 22, g] = ialy + (wz * ivlx - wx * ivlz)
            WT[i, 23, g] = ialz + (wx * ivly - wy * ivlx)
            WT[i, 24, g] = ianx + (wy * ivnz - wz * ivny) + (vy * ivlz - vz * ivly)
            WT[i, 25, g] = iany + (wz * ivnx - wx * ivnz) + (vz * ivlx - vx * ivlz)
            WT[i, 26, g] = ianz + (wx * ivny - wy * ivnx) + (vx * ivly - vy * ivlx)
    for i in range(n - 1, -1, -1):
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        for g in range(G):
            CT[i, g] = x * WT[i, 12, g] + y * WT[i, 13, g] + z * WT[i, 14, g]
            AT[i, g] = x * WT[i, 18, g] + y * WT[i, 19, g] + z * WT[i, 20, g]
            BT[i, g] = x * WT[i, 24, g] + y * WT[i, 25, g] + z * WT[i, 26, g]
        if i == 0:
            break
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        for g in range(G):
            r00, r01, r02 = WT[i, 0, g], WT[i, 1, g], WT[i, 2, g]
            r10, r11, r12 = WT[i, 3, g], WT[i, 4, g], WT[i, 5, g]
            r20, r21, r22 = WT[i, 6, g], WT[i, 7, g], WT[i, 8, g]
            for base in (9, 15, 21):
                flx, fly, flz = WT[i, base, g], WT[i, base + 1, g], WT[i, base + 2, g]
                fnx, fny, fnz = WT[i, base + 3, g], WT[i, base + 4, g], WT[i, base + 5, g]
                fpx = r00 * flx + r01 * fly + r02 * flz
                fpy = r10 * flx + r11 * fly + r12 * flz
                fpz = r20 * flx + r21 * fly + r22 * flz
                WT[i - 1, base, g] += fpx
                WT[i - 1, base + 1, g] += fpy
                WT[i - 1, base + 2, g] += fpz
                WT[i - 1, base + 3, g] += r00 * fnx + r01 * fny + r02 * fnz + (py * fpz - pz * fpy)
                WT[i - 1, base + 4, g] += r10 * fnx + r11 * fny + r12 * fnz + (pz * fpx - px * fpz)
                WT[i - 1, base + 5, g] += r20 * fnx + r21 * fny + r22 * fnz + (px * fpy - py * fpx)
    for i in range(n):  # armature: a diagonal term of M
        ai = armature[i]
        if ai != 0.0:
            for g in range(G):
                AT[i, g] += ai * dqT[i, g]
                BT[i, g] += ai * ddqT[i, g]
