"""Rigid-body dynamics of any serial chain of revolute joints, sized n at run time.

The paper's arm has a hand-written model (``sim/arm.py``, its fast path); every other robot is a
:class:`SerialChain`: per joint, the fixed pose of its frame in the parent joint's frame at q = 0,
its axis, and the link it moves (mass, centre of mass and rotational inertia about the centre
of mass, in the joint's frame), plus gravity in the base frame. A URDF's chain is read into one
by :mod:`rafnn_cli.robot_files`.

The kernels are the recursive Newton–Euler algorithm in each link's own frame
(:func:`inverse_dynamics`: τ = M(q) q̈ + C(q, q̇) q̇ + g(q)), the joint-space inertia matrix as
its columns (:func:`mass_matrix`: τ of a unit q̈ with no velocity and no gravity), and forward
dynamics by a Cholesky solve of M q̈ = τ − C q̇ − g (:func:`forward_dynamics`). Friction and
the dead zone are the plant's, not the chain's. Tested against Pinocchio's RNEA, CRBA and ABA
(``tests/test_chain.py``). Pure numerics: arrays in, arrays out.

Frames: joint i's frame sits at the joint; a vector v given in frame i is ``R_i v`` in frame
i − 1, with R_i = rotation_i · Rot(axis_i, q_i) and the joint's origin at ``translation_i`` in
frame i − 1 (frame 0 is the base).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rafnn_cli.sim.specs import SerialChain as SerialChain  # re-exported: the chain's arrays


@njit(cache=True, inline="always")
def _cross(a, b, out):  # pragma: no cover - compiled
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True, inline="always")
def _joint_rotation(rotation, axis, angle, out):  # pragma: no cover - compiled
    """out = rotation · Rot(axis, angle) (Rodrigues' formula; ``axis`` a unit vector)."""
    c, s = np.cos(angle), np.sin(angle)
    v = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    r00, r01, r02 = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    r10, r11, r12 = y * x * v + z * s, c + y * y * v, y * z * v - x * s
    r20, r21, r22 = z * x * v - y * s, z * y * v + x * s, c + z * z * v
    for i in range(3):
        a, b, d = rotation[i, 0], rotation[i, 1], rotation[i, 2]
        out[i, 0] = a * r00 + b * r10 + d * r20
        out[i, 1] = a * r01 + b * r11 + d * r21
        out[i, 2] = a * r02 + b * r12 + d * r22


@njit(cache=True, inline="always")
def _transpose_times(r, v, out):  # pragma: no cover - compiled
    """out = rᵀ v."""
    for i in range(3):
        out[i] = r[0, i] * v[0] + r[1, i] * v[1] + r[2, i] * v[2]


@njit(cache=True, inline="always")
def _times(r, v, out):  # pragma: no cover - compiled
    """out = r v."""
    for i in range(3):
        out[i] = r[i, 0] * v[0] + r[i, 1] * v[1] + r[i, 2] * v[2]


@njit(cache=True)
def _newton_euler(
    rotation, translation, axis, mass, com, inertia, base_acceleration, q, qd, qdd, out_tau
):  # pragma: no cover - compiled
    """τ of the chain moving with (q, q̇, q̈) when the base accelerates by ``base_acceleration``
    (−gravity for the physical chain: the standard trick that puts gravity into every link)."""
    n = q.shape[0]
    rotations = np.empty((n, 3, 3))
    omega = np.zeros(3)  # angular velocity of the parent frame, in the parent frame
    omega_dot = np.zeros(3)
    accel = base_acceleration.copy()  # linear acceleration of the parent frame's origin
    forces = np.empty((n, 3))
    moments = np.empty((n, 3))
    t1 = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    w = np.empty(3)
    wd = np.empty(3)
    a = np.empty(3)
    for i in range(n):
        r = rotations[i]
        _joint_rotation(rotation[i], axis[i], q[i], r)
        p = translation[i]
        # the parent's origin acceleration carried to joint i's origin, then into frame i
        _cross(omega_dot, p, t1)
        _cross(omega, p, t2)
        _cross(omega, t2, t3)
        for k in range(3):
            t1[k] = accel[k] + t1[k] + t3[k]
        _transpose_times(r, t1, a)
        _transpose_times(r, omega, w)
        _transpose_times(r, omega_dot, wd)
        for k in range(3):
            w[k] += axis[i, k] * qd[i]
        # ω̇_i = Rᵀ ω̇_{i−1} + z q̈ + ω_i × z q̇ (ω_i already includes z q̇; ω_i × z q̇ is the same)
        _cross(w, axis[i], t1)
        for k in range(3):
            wd[k] += axis[i, k] * qdd[i] + t1[k] * qd[i]
        # acceleration of the centre of mass, the link's force and moment about it
        c = com[i]
        _cross(wd, c, t1)
        _cross(w, c, t2)
        _cross(w, t2, t3)
        for k in range(3):
            forces[i, k] = mass[i] * (a[k] + t1[k] + t3[k])
        _times(inertia[i], wd, t1)
        _times(inertia[i], w, t2)
        _cross(w, t2, t3)
        for k in range(3):
            moments[i, k] = t1[k] + t3[k]
        omega[:] = w
        omega_dot[:] = wd
        accel[:] = a
    f = np.zeros(3)  # force and moment (about joint i's origin) the child chain exerts, frame i
    m = np.zeros(3)
    for i in range(n - 1, -1, -1):
        _cross(com[i], forces[i], t1)
        for k in range(3):
            m[k] = moments[i, k] + t1[k] + m[k]
            f[k] = forces[i, k] + f[k]
        out_tau[i] = axis[i, 0] * m[0] + axis[i, 1] * m[1] + axis[i, 2] * m[2]
        if i > 0:
            # into frame i − 1, about its origin: n ← R n + p × (R f), f ← R f
            r = rotations[i]
            _times(r, f, t1)
            _times(r, m, t2)
            _cross(translation[i], t1, t3)
            for k in range(3):
                f[k] = t1[k]
                m[k] = t2[k] + t3[k]


@njit(cache=True)
def inverse_dynamics(rotation, translation, axis, mass, com, inertia, gravity, q, qd, qdd, out_tau):  # pragma: no cover
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (recursive Newton–Euler)."""
    _newton_euler(rotation, translation, axis, mass, com, inertia, -gravity, q, qd, qdd, out_tau)


@njit(cache=True)
def mass_matrix(rotation, translation, axis, mass, com, inertia, q, out):  # pragma: no cover - compiled
    """M(q), column j the torques of q̈ = e_j at rest without gravity."""
    n = q.shape[0]
    zero = np.zeros(n)
    unit = np.zeros(n)
    still = np.zeros(3)
    column = np.empty(n)
    for j in range(n):
        unit[j] = 1.0
        _newton_euler(rotation, translation, axis, mass, com, inertia, still, q, zero, unit, column)
        unit[j] = 0.0
        for i in range(n):
            out[i, j] = column[i]


@njit(cache=True)
def forward_dynamics(
    rotation, translation, axis, mass, com, inertia, gravity, q, qd, tau, out_qdd
):  # pragma: no cover - compiled
    """q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)), by a Cholesky factorisation of M."""
    n = q.shape[0]
    bias = np.empty(n)
    _newton_euler(rotation, translation, axis, mass, com, inertia, -gravity, q, qd, np.zeros(n), bias)
    m = np.empty((n, n))
    mass_matrix(rotation, translation, axis, mass, com, inertia, q, m)
    for j in range(n):  # in place: the lower triangle becomes L, M = L Lᵀ
        total = m[j, j]
        for k in range(j):
            total -= m[j, k] * m[j, k]
        m[j, j] = np.sqrt(total)
        for i in range(j + 1, n):
            total = m[i, j]
            for k in range(j):
                total -= m[i, k] * m[j, k]
            m[i, j] = total / m[j, j]
    for i in range(n):  # L y = τ − b
        total = tau[i] - bias[i]
        for k in range(i):
            total -= m[i, k] * out_qdd[k]
        out_qdd[i] = total / m[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ q̈ = y
        total = out_qdd[i]
        for k in range(i + 1, n):
            total -= m[k, i] * out_qdd[k]
        out_qdd[i] = total / m[i, i]
