"""A compiled serial-chain RNEA built from a pinocchio model, validated against pinocchio.rnea.

Supports chains of 1-DoF revolute joints (RX/RY/RZ and unaligned revolute) whose parent is the
previous joint; anything else makes ``compile_rnea`` return None and the caller uses pinocchio.
"""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "race", "numba"))

from numba import njit  # noqa: E402


@njit(cache=True, fastmath=False, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, fastmath=False, inline="always")
def _joint_rotation(P, axis, angle):
    """Rotation of a revolute joint's frame in its parent: placement P times Rot(axis, angle)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    j00 = c + x * x * C
    j01 = x * y * C - z * s
    j02 = x * z * C + y * s
    j10 = y * x * C + z * s
    j11 = c + y * y * C
    j12 = y * z * C - x * s
    j20 = z * x * C - y * s
    j21 = z * y * C + x * s
    j22 = c + z * z * C
    return (
        P[0, 0] * j00 + P[0, 1] * j10 + P[0, 2] * j20,
        P[0, 0] * j01 + P[0, 1] * j11 + P[0, 2] * j21,
        P[0, 0] * j02 + P[0, 1] * j12 + P[0, 2] * j22,
        P[1, 0] * j00 + P[1, 1] * j10 + P[1, 2] * j20,
        P[1, 0] * j01 + P[1, 1] * j11 + P[1, 2] * j21,
        P[1, 0] * j02 + P[1, 1] * j12 + P[1, 2] * j22,
        P[2, 0] * j00 + P[2, 1] * j10 + P[2, 2] * j20,
        P[2, 0] * j01 + P[2, 1] * j11 + P[2, 2] * j21,
        P[2, 0] * j02 + P[2, 1] * j12 + P[2, 2] * j22,
    )


@njit(cache=True, fastmath=False)
def rnea(Rp, pp, axes, mass, com, inertia, gravity, q, qd, qdd, out, W):
    """tau = M(q) qdd + C(q, qd) qd + g(q) for a serial revolute chain (body-frame spatial algebra).

    Allocation-free: ``W`` is a work array of shape (n, 15) (rotation 9, force 6)."""
    n = q.shape[0]
    pvlx = pvly = pvlz = 0.0
    pvwx = pvwy = pvwz = 0.0
    palx, paly, palz = -gravity[0], -gravity[1], -gravity[2]
    pawx = pawy = pawz = 0.0
    for i in range(n):
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _joint_rotation(Rp[i], axes[i], q[i])
        W[i, 0], W[i, 1], W[i, 2] = r00, r01, r02
        W[i, 3], W[i, 4], W[i, 5] = r10, r11, r12
        W[i, 6], W[i, 7], W[i, 8] = r20, r21, r22
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        # parent motion in this body's frame: w = R^T w_p, v = R^T (v_p - p x w_p)
        cx, cy, cz = _cross(px, py, pz, pvwx, pvwy, pvwz)
        tx, ty, tz = pvlx - cx, pvly - cy, pvlz - cz
        vx = r00 * tx + r10 * ty + r20 * tz
        vy = r01 * tx + r11 * ty + r21 * tz
        vz = r02 * tx + r12 * ty + r22 * tz
        wx = r00 * pvwx + r10 * pvwy + r20 * pvwz
        wy = r01 * pvwx + r11 * pvwy + r21 * pvwz
        wz = r02 * pvwx + r12 * pvwy + r22 * pvwz
        cx, cy, cz = _cross(px, py, pz, pawx, pawy, pawz)
        tx, ty, tz = palx - cx, paly - cy, palz - cz
        alx = r00 * tx + r10 * ty + r20 * tz
        aly = r01 * tx + r11 * ty + r21 * tz
        alz = r02 * tx + r12 * ty + r22 * tz
        awx = r00 * pawx + r10 * pawy + r20 * pawz
        awy = r01 * pawx + r11 * pawy + r21 * pawz
        awz = r02 * pawx + r12 * pawy + r22 * pawz
        qdi, qddi = qd[i], qdd[i]
        sjx, sjy, sjz = x * qdi, y * qdi, z * qdi
        wx, wy, wz = wx + sjx, wy + sjy, wz + sjz
        # a += S qdd + v x (S qd)
        cx, cy, cz = _cross(wx, wy, wz, sjx, sjy, sjz)
        awx, awy, awz = awx + x * qddi + cx, awy + y * qddi + cy, awz + z * qddi + cz
        cx, cy, cz = _cross(vx, vy, vz, sjx, sjy, sjz)
        alx, aly, alz = alx + cx, aly + cy, alz + cz
        # f = I a + v x* (I v)
        m = mass[i]
        gx, gy, gz = com[i, 0], com[i, 1], com[i, 2]
        I = inertia[i]
        cx, cy, cz = _cross(gx, gy, gz, wx, wy, wz)
        ivlx, ivly, ivlz = m * (vx - cx), m * (vy - cy), m * (vz - cz)
        cx, cy, cz = _cross(gx, gy, gz, ivlx, ivly, ivlz)
        ivnx = I[0, 0] * wx + I[0, 1] * wy + I[0, 2] * wz + cx
        ivny = I[1, 0] * wx + I[1, 1] * wy + I[1, 2] * wz + cy
        ivnz = I[2, 0] * wx + I[2, 1] * wy + I[2, 2] * wz + cz
        cx, cy, cz = _cross(gx, gy, gz, awx, awy, awz)
        ialx, ialy, ialz = m * (alx - cx), m * (aly - cy), m * (alz - cz)
        cx, cy, cz = _cross(gx, gy, gz, ialx, ialy, ialz)
        ianx = I[0, 0] * awx + I[0, 1] * awy + I[0, 2] * awz + cx
        iany = I[1, 0] * awx + I[1, 1] * awy + I[1, 2] * awz + cy
        ianz = I[2, 0] * awx + I[2, 1] * awy + I[2, 2] * awz + cz
        cx, cy, cz = _cross(wx, wy, wz, ivlx, ivly, ivlz)
        W[i, 9], W[i, 10], W[i, 11] = ialx + cx, ialy + cy, ialz + cz
        cx, cy, cz = _cross(wx, wy, wz, ivnx, ivny, ivnz)
        dx, dy, dz = _cross(vx, vy, vz, ivlx, ivly, ivlz)
        W[i, 12], W[i, 13], W[i, 14] = ianx + cx + dx, iany + cy + dy, ianz + cz + dz
        pvlx, pvly, pvlz, pvwx, pvwy, pvwz = vx, vy, vz, wx, wy, wz
        palx, paly, palz, pawx, pawy, pawz = alx, aly, alz, awx, awy, awz
    for i in range(n - 1, -1, -1):
        out[i] = axes[i, 0] * W[i, 12] + axes[i, 1] * W[i, 13] + axes[i, 2] * W[i, 14]
        if i > 0:
            r00, r01, r02 = W[i, 0], W[i, 1], W[i, 2]
            r10, r11, r12 = W[i, 3], W[i, 4], W[i, 5]
            r20, r21, r22 = W[i, 6], W[i, 7], W[i, 8]
            flx, fly, flz = W[i, 9], W[i, 10], W[i, 11]
            fnx, fny, fnz = W[i, 12], W[i, 13], W[i, 14]
            fpx = r00 * flx + r01 * fly + r02 * flz
            fpy = r10 * flx + r11 * fly + r12 * flz
            fpz = r20 * flx + r21 * fly + r22 * flz
            cx, cy, cz = _cross(pp[i, 0], pp[i, 1], pp[i, 2], fpx, fpy, fpz)
            W[i - 1, 9] += fpx
            W[i - 1, 10] += fpy
            W[i - 1, 11] += fpz
            W[i - 1, 12] += r00 * fnx + r01 * fny + r02 * fnz + cx
            W[i - 1, 13] += r10 * fnx + r11 * fny + r12 * fnz + cy
            W[i - 1, 14] += r20 * fnx + r21 * fny + r22 * fnz + cz


@njit(cache=True, fastmath=False)
def _coeffs_one(Rp, pp, axes, mass, com, inertia, gravity, q, dq, ddq, Ao, Bo, Co, W):
    """One sweep for the three RNEAs of a gridpoint, sharing the joint transforms:
    c = g(q) (gravity only), a = M(q) q' (v = 0), b = M(q) q'' + C(q, q') q' (no gravity).
    W: (n, 27) work array (rotation 9, and force pairs for the three channels 18)."""
    n = q.shape[0]
    # channel c: acceleration -g; channel a: acceleration from q'; channel b: velocity q', acceleration q''
    aal_x = aal_y = aal_z = 0.0
    aaw_x = aaw_y = aaw_z = 0.0
    bvl_x = bvl_y = bvl_z = 0.0
    bvw_x = bvw_y = bvw_z = 0.0
    bal_x = bal_y = bal_z = 0.0
    baw_x = baw_y = baw_z = 0.0
    cl_x, cl_y, cl_z = -gravity[0], -gravity[1], -gravity[2]
    for i in range(n):
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _joint_rotation(Rp[i], axes[i], q[i])
        W[i, 0], W[i, 1], W[i, 2] = r00, r01, r02
        W[i, 3], W[i, 4], W[i, 5] = r10, r11, r12
        W[i, 6], W[i, 7], W[i, 8] = r20, r21, r22
        px, py, pz = pp[i, 0], pp[i, 1], pp[i, 2]
        m = mass[i]
        gx, gy, gz = com[i, 0], com[i, 1], com[i, 2]
        I = inertia[i]
        # ---- channel c (gravity, v = 0, angular acc 0): a_l = R^T a_l_parent
        tx, ty, tz = cl_x, cl_y, cl_z
        cl_x = r00 * tx + r10 * ty + r20 * tz
        cl_y = r01 * tx + r11 * ty + r21 * tz
        cl_z = r02 * tx + r12 * ty + r22 * tz
        W[i, 9], W[i, 10], W[i, 11] = m * cl_x, m * cl_y, m * cl_z
        ex, ey, ez = _cross(gx, gy, gz, m * cl_x, m * cl_y, m * cl_z)
        W[i, 12], W[i, 13], W[i, 14] = ex, ey, ez
        # ---- channel a (v = 0, qdd = dq, no gravity)
        ex, ey, ez = _cross(px, py, pz, aaw_x, aaw_y, aaw_z)
        tx, ty, tz = aal_x - ex, aal_y - ey, aal_z - ez
        alx = r00 * tx + r10 * ty + r20 * tz
        aly = r01 * tx + r11 * ty + r21 * tz
        alz = r02 * tx + r12 * ty + r22 * tz
        awx = r00 * aaw_x + r10 * aaw_y + r20 * aaw_z + x * dq[i]
        awy = r01 * aaw_x + r11 * aaw_y + r21 * aaw_z + y * dq[i]
        awz = r02 * aaw_x + r12 * aaw_y + r22 * aaw_z + z * dq[i]
        ex, ey, ez = _cross(gx, gy, gz, awx, awy, awz)
        flx, fly, flz = m * (alx - ex), m * (aly - ey), m * (alz - ez)
        ex, ey, ez = _cross(gx, gy, gz, flx, fly, flz)
        W[i, 15], W[i, 16], W[i, 17] = flx, fly, flz
        W[i, 18] = I[0, 0] * awx + I[0, 1] * awy + I[0, 2] * awz + ex
        W[i, 19] = I[1, 0] * awx + I[1, 1] * awy + I[1, 2] * awz + ey
        W[i, 20] = I[2, 0] * awx + I[2, 1] * awy + I[2, 2] * awz + ez
        aal_x, aal_y, aal_z, aaw_x, aaw_y, aaw_z = alx, aly, alz, awx, awy, awz
        # ---- channel b (v = dq, qdd = ddq, no gravity): full RNEA body
        ex, ey, ez = _cross(px, py, pz, bvw_x, bvw_y, bvw_z)
        tx, ty, tz = bvl_x - ex, bvl_y - ey, bvl_z - ez
        vx = r00 * tx + r10 * ty + r20 * tz
        vy = r01 * tx + r11 * ty + r21 * tz
        vz = r02 * tx + r12 * ty + r22 * tz
        wx = r00 * bvw_x + r10 * bvw_y + r20 * bvw_z
        wy = r01 * bvw_x + r11 * bvw_y + r21 * bvw_z
        wz = r02 * bvw_x + r12 * bvw_y + r22 * bvw_z
        ex, ey, ez = _cross(px, py, pz, baw_x, baw_y, baw_z)
        tx, ty, tz = bal_x - ex, bal_y - ey, bal_z - ez
        alx = r00 * tx + r10 * ty + r20 * tz
        aly = r01 * tx + r11 * ty + r21 * tz
        alz = r02 * tx + r12 * ty + r22 * tz
        awx = r00 * baw_x + r10 * baw_y + r20 * baw_z
        awy = r01 * baw_x + r11 * baw_y + r21 * baw_z
        awz = r02 * baw_x + r12 * baw_y + r22 * baw_z
        sjx, sjy, sjz = x * dq[i], y * dq[i], z * dq[i]
        wx, wy, wz = wx + sjx, wy + sjy, wz + sjz
        ex, ey, ez = _cross(wx, wy, wz, sjx, sjy, sjz)
        awx, awy, awz = awx + x * ddq[i] + ex, awy + y * ddq[i] + ey, awz + z * ddq[i] + ez
        ex, ey, ez = _cross(vx, vy, vz, sjx, sjy, sjz)
        alx, aly, alz = alx + ex, aly + ey, alz + ez
        ex, ey, ez = _cross(gx, gy, gz, wx, wy, wz)
        ivlx, ivly, ivlz = m * (vx - ex), m * (vy - ey), m * (vz - ez)
        ex, ey, ez = _cross(gx, gy, gz, ivlx, ivly, ivlz)
        ivnx = I[0, 0] * wx + I[0, 1] * wy + I[0, 2] * wz + ex
        ivny = I[1, 0] * wx + I[1, 1] * wy + I[1, 2] * wz + ey
        ivnz = I[2, 0] * wx + I[2, 1] * wy + I[2, 2] * wz + ez
        ex, ey, ez = _cross(gx, gy, gz, awx, awy, awz)
        ialx, ialy, ialz = m * (alx - ex), m * (aly - ey), m * (alz - ez)
        ex, ey, ez = _cross(gx, gy, gz, ialx, ialy, ialz)
        ianx = I[0, 0] * awx + I[0, 1] * awy + I[0, 2] * awz + ex
        iany = I[1, 0] * awx + I[1, 1] * awy + I[1, 2] * awz + ey
        ianz = I[2, 0] * awx + I[2, 1] * awy + I[2, 2] * awz + ez
        ex, ey, ez = _cross(wx, wy, wz, ivlx, ivly, ivlz)
        W[i, 21], W[i, 22], W[i, 23] = ialx + ex, ialy + ey, ialz + ez
        ex, ey, ez = _cross(wx, wy, wz, ivnx, ivny, ivnz)
        dx, dy, dz = _cross(vx, vy, vz, ivlx, ivly, ivlz)
        W[i, 24], W[i, 25], W[i, 26] = ianx + ex + dx, iany + ey + dy, ianz + ez + dz
        bvl_x, bvl_y, bvl_z, bvw_x, bvw_y, bvw_z = vx, vy, vz, wx, wy, wz
        bal_x, bal_y, bal_z, baw_x, baw_y, baw_z = alx, aly, alz, awx, awy, awz
    for i in range(n - 1, -1, -1):
        ax_, ay_, az_ = axes[i, 0], axes[i, 1], axes[i, 2]
        Co[i] = ax_ * W[i, 12] + ay_ * W[i, 13] + az_ * W[i, 14]
        Ao[i] = ax_ * W[i, 18] + ay_ * W[i, 19] + az_ * W[i, 20]
        Bo[i] = ax_ * W[i, 24] + ay_ * W[i, 25] + az_ * W[i, 26]
        if i > 0:
            r00, r01, r02 = W[i, 0], W[i, 1], W[i, 2]
            r10, r11, r12 = W[i, 3], W[i, 4], W[i, 5]
            r20, r21, r22 = W[i, 6], W[i, 7], W[i, 8]
            for base in (9, 15, 21):
                flx, fly, flz = W[i, base], W[i, base + 1], W[i, base + 2]
                fnx, fny, fnz = W[i, base + 3], W[i, base + 4], W[i, base + 5]
                fpx = r00 * flx + r01 * fly + r02 * flz
                fpy = r10 * flx + r11 * fly + r12 * flz
                fpz = r20 * flx + r21 * fly + r22 * flz
                ex, ey, ez = _cross(pp[i, 0], pp[i, 1], pp[i, 2], fpx, fpy, fpz)
                W[i - 1, base] += fpx
                W[i - 1, base + 1] += fpy
                W[i - 1, base + 2] += fpz
                W[i - 1, base + 3] += r00 * fnx + r01 * fny + r02 * fnz + ex
                W[i - 1, base + 4] += r10 * fnx + r11 * fny + r12 * fnz + ey
                W[i - 1, base + 5] += r20 * fnx + r21 * fny + r22 * fnz + ez


@njit(cache=True, fastmath=False)
def path_torque_coefficients(Rp, pp, axes, mass, com, inertia, gravity, qs, dqs, ddqs, A, B, C):
    """Per gridpoint: c = g(q), a = M q', b = M q'' + q'^T C q' (three RNEAs each)."""
    G, n = qs.shape
    W = np.empty((n, 27))
    for k in range(G):
        _coeffs_one(Rp, pp, axes, mass, com, inertia, gravity, qs[k], dqs[k], ddqs[k], A[k], B[k], C[k], W)


@njit(cache=True, fastmath=False)
def torques(Rp, pp, axes, mass, com, inertia, gravity, q, qd, qdd, out):
    W = np.empty((q.shape[1], 15))
    for k in range(q.shape[0]):
        rnea(Rp, pp, axes, mass, com, inertia, gravity, q[k], qd[k], qdd[k], out[k], W)


class CompiledChain:
    """The model's arrays for the compiled RNEA."""

    def __init__(self, Rp, pp, axes, mass, com, inertia, gravity):
        self.args = (Rp, pp, axes, mass, com, inertia, gravity)

    def rnea(self, q, qd, qdd):
        q = np.asarray(q, float)
        out = np.empty(q.shape[0])
        rnea(*self.args, q, np.asarray(qd, float), np.asarray(qdd, float), out, np.empty((q.shape[0], 15)))
        return out

    def coefficients(self, qs, dqs, ddqs):
        G, n = qs.shape
        A, B, C = np.empty((G, n)), np.empty((G, n)), np.empty((G, n))
        path_torque_coefficients(*self.args, qs, dqs, ddqs, A, B, C)
        return A, B, C

    def torques(self, q, qd, qdd):
        out = np.empty_like(q)
        torques(*self.args, q, qd, qdd, out)
        return out


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def compile_rnea(model, n_checks: int = 20, tol: float = 1e-10) -> CompiledChain | None:
    """Build the compiled chain; None (use pinocchio) when unsupported or not equal to pin.rnea."""
    import pinocchio as pin

    if model.nv != model.nq or np.any(np.asarray(model.armature) != 0):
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
    chain = CompiledChain(Rp, pp, axes, mass, com, inertia, np.asarray(model.gravity.linear, dtype=float).copy())
    data = model.createData()
    rng = np.random.default_rng(12345)
    for _ in range(n_checks):
        q, qd, qdd = rng.uniform(-2, 2, (3, n))
        ref = pin.rnea(model, data, q, qd, qdd)
        if not np.allclose(chain.rnea(q, qd, qdd), ref, rtol=0, atol=tol * max(1.0, np.abs(ref).max())):
            return None
    return chain
