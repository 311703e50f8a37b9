"""Raw quaternion arithmetic for the hot paths, vectorized over samples.

Quaternions are arrays (..., 4), scalar first [w, x, y, z], Hamilton product, and a
quaternion q_b^n rotates body vectors into the navigation frame: v^n = q ⊗ v^b ⊗ q*.
This is the seed's T_b^n.  Conversions that are not in a hot loop may as well use
``scipy.spatial.transform.Rotation``; this module exists because the generator must not pay
scipy's import time and because the reference integrator needs a cumulative product.
"""

from __future__ import annotations

import numpy as np


def multiply(p, q):
    """Hamilton product p ⊗ q, shape (..., 4)."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def cross(a, b):
    """Cross product of 3-vectors along the last axis (numpy's np.cross is ~2x slower)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def conjugate(q):
    """Conjugate (the inverse of a unit quaternion)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q):
    """Scale to unit norm."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotate(q, v):
    """Rotate vectors v (..., 3) by q: q ⊗ v ⊗ q*, without forming the matrix.

    v + w t + u × t with t = 2 u × v (u the vector part of q), component by component.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    t0 = 2.0 * (y * v2 - z * v1)
    t1 = 2.0 * (z * v0 - x * v2)
    t2 = 2.0 * (x * v1 - y * v0)
    out = np.empty(np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,))
    out[..., 0] = v0 + w * t0 + (y * t2 - z * t1)
    out[..., 1] = v1 + w * t1 + (z * t0 - x * t2)
    out[..., 2] = v2 + w * t2 + (x * t1 - y * t0)
    return out


def to_dcm(q):
    """Direction cosine matrix (..., 3, 3) of q (the matrix that rotates like q)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = w * w + x * x - y * y - z * z
    out[..., 0, 1] = 2.0 * (x * y - w * z)
    out[..., 0, 2] = 2.0 * (x * z + w * y)
    out[..., 1, 0] = 2.0 * (x * y + w * z)
    out[..., 1, 1] = w * w - x * x + y * y - z * z
    out[..., 1, 2] = 2.0 * (y * z - w * x)
    out[..., 2, 0] = 2.0 * (x * z - w * y)
    out[..., 2, 1] = 2.0 * (y * z + w * x)
    out[..., 2, 2] = w * w - x * x - y * y + z * z
    return out


def from_dcm(C):
    """Unit quaternion (w >= 0) of a rotation matrix (..., 3, 3); Shepperd's stable branch."""
    C = np.asarray(C, dtype=float)
    tr = C[..., 0, 0] + C[..., 1, 1] + C[..., 2, 2]
    cand = np.stack([tr, C[..., 0, 0], C[..., 1, 1], C[..., 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(C.shape[:-2] + (4,))
    m = k == 0
    s = np.sqrt(1.0 + tr[m]) * 2.0
    q[m] = np.stack(
        [
            0.25 * s,
            (C[m, 2, 1] - C[m, 1, 2]) / s,
            (C[m, 0, 2] - C[m, 2, 0]) / s,
            (C[m, 1, 0] - C[m, 0, 1]) / s,
        ],
        axis=-1,
    )
    for i, (a, b, c) in enumerate([(0, 1, 2), (1, 2, 0), (2, 0, 1)], start=1):
        m = k == i
        s = np.sqrt(1.0 + C[m, a, a] - C[m, b, b] - C[m, c, c]) * 2.0
        comp = np.empty(s.shape + (4,))
        comp[..., 0] = (C[m, c, b] - C[m, b, c]) / s
        comp[..., 1 + a] = 0.25 * s
        comp[..., 1 + b] = (C[m, b, a] + C[m, a, b]) / s
        comp[..., 1 + c] = (C[m, c, a] + C[m, a, c]) / s
        q[m] = comp
    return canonical(q)


def canonical(q):
    """The representative with w >= 0 (q and -q are the same rotation)."""
    return np.where(q[..., :1] < 0.0, -q, q)


def from_rotvec(phi):
    """Quaternion exp(phi / 2) of rotation vectors phi (..., 3) [rad], exact at small angles."""
    phi = np.asarray(phi, dtype=float)
    a2 = np.einsum("...i,...i->...", phi, phi)
    a = np.sqrt(a2)
    half = 0.5 * a
    # sin(a/2)/a by its Taylor series where a is tiny, to keep full precision.
    small = a < 1e-4
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, np.sin(half) / a)
    return np.concatenate([np.cos(half)[..., None], k[..., None] * phi], axis=-1)


def to_rotvec(q):
    """Rotation vectors (..., 3) [rad] of quaternions, the inverse of :func:`from_rotvec`."""
    q = canonical(np.asarray(q, dtype=float))
    v = q[..., 1:]
    angle = 2.0 * np.arctan2(np.linalg.norm(v, axis=-1), q[..., 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        # angle / sin(angle / 2) by its Taylor series where the angle is tiny.
        scale = np.where(angle < 1e-4, 2.0 + angle**2 / 12.0, angle / np.sin(0.5 * angle))
    return v * scale[..., None]


def from_axis_angle(axis, angle):
    """Quaternion of a rotation by ``angle`` [rad] about unit ``axis`` (..., 3)."""
    half = 0.5 * np.asarray(angle, dtype=float)
    return np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], axis=-1)


def from_euler(yaw, pitch, roll):
    """q_b^n of z-y-x Euler angles [rad]: C_b^n = R_z(yaw) R_y(pitch) R_x(roll)."""
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    out = np.empty(np.shape(cy) + (4,))
    out[..., 0] = cy * cp * cr + sy * sp * sr
    out[..., 1] = cy * cp * sr - sy * sp * cr
    out[..., 2] = cy * sp * cr + sy * cp * sr
    out[..., 3] = sy * cp * cr - cy * sp * sr
    return out


def to_euler(q):
    """z-y-x Euler angles (yaw, pitch, roll) [rad] of q_b^n; yaw wrapped to (-pi, pi].

    At pitch = +-90 deg (gimbal lock) yaw and roll are not separable; the whole rotation is
    then put into yaw and roll is 0.  Near it each of them is ill-conditioned (1 / cos(pitch)),
    but sign(pitch) roll - yaw is not: it is taken from the elements that stay of order one,
    so that the angles give back the rotation to rounding however close to the lock.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 * (w * y - x * z)  # -C_31 = sin(pitch)
    c11 = 1.0 - 2.0 * (y * y + z * z)
    c21 = 2.0 * (w * z + x * y)
    cos_pitch = np.hypot(c11, c21)
    # atan2 of sin and cos keeps full precision near +-90 deg, where arcsin loses half the digits.
    pitch = np.arctan2(s, cos_pitch)
    yaw = np.arctan2(c21, c11)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    near = cos_pitch < 0.25
    if np.any(near):
        yaw, roll = yaw.copy(), roll.copy()
        w, x, y, z, sign = w[near], x[near], y[near], z[near], np.sign(s[near])
        # With sign = sign(sin(pitch)) and d = sign roll - yaw: C_12 - sign C_23 =
        # (1 + |sin|) sin(d) and C_22 + sign C_13 = (1 + |sin|) cos(d), exactly.
        c12, c23 = 2.0 * (x * y - w * z), 2.0 * (y * z - w * x)
        c22, c13 = 1.0 - 2.0 * (x * x + z * z), 2.0 * (x * z + w * y)
        d = np.arctan2(c12 - sign * c23, c22 + sign * c13)
        lock = cos_pitch[near] < 1e-12
        roll[near] = np.where(lock, 0.0, roll[near])
        yaw[near] = sign * roll[near] - d
    return wrap_pi(yaw), pitch, roll


def wrap_pi(angle):
    """Wrap angles [rad] to (-pi, pi]."""
    out = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(out == -np.pi, np.pi, out)


def cumulative_product(q):
    """Running products q_0 ⊗ q_1 ⊗ ... ⊗ q_k for every k, shape (n, 4).

    A Hillis-Steele scan: log2(n) vectorized passes instead of n sequential products, and
    each result is a product tree of depth log2(n), so rounding grows like log n, not n.
    """
    out = np.array(q, dtype=float, copy=True)
    n = out.shape[0]
    d = 1
    while d < n:
        out[d:] = multiply(out[:-d], out[d:])
        d *= 2
    return out


def angle_between(p, q):
    """Rotation angle [rad] of p* ⊗ q, accurate for tiny angles."""
    r = multiply(conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))
