"""Rigid-body dynamics of any serial chain of revolute joints, sized n at run time.

The paper's arm has a hand-written model (``sim/arm.py``, its fast path); every other robot is a
:class:`SerialChain`: per joint, the fixed pose of its frame in the parent joint's frame at q = 0,
its axis, and the link it moves (mass, centre of mass and rotational inertia about the centre
of mass, in the joint's frame), plus gravity in the base frame. A URDF's chain is read into one
by :mod:`rafnn_cli.robot_files`.

:func:`pack` turns a chain into one flat vector: what does not depend on q, computed once, then a
workspace the kernels write (so a call allocates nothing; a vector serves one caller at a time).
The kernels over it, in spatial (6-D) algebra written out in scalars (Featherstone, *Rigid Body
Dynamics Algorithms*, 2008):

- :func:`forward_dynamics`: q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)) by the articulated-body
  algorithm (ch. 7), O(n) and no matrix to factor;
- :func:`inverse_dynamics`: τ = M(q) q̈ + C(q, q̇) q̇ + g(q) by the recursive Newton–Euler
  algorithm (ch. 5);
- :func:`mass_matrix`: M(q) by columns, each the torques of a unit q̈ at rest less gravity's.

Friction and the dead zone are the plant's, not the chain's. Tested against Pinocchio's ABA,
RNEA and CRBA and against ``sim/arm.py`` (``tests/test_chain.py``). Pure numerics: arrays in,
arrays out.

Frames: joint i's frame sits at the joint; a vector v given in frame i is ``R_i v`` in frame
i − 1, with R_i = rotation_i · Rot(axis_i, q_i) and the joint's origin at ``translation_i`` in
frame i − 1 (frame 0 is the base). The kernels work in each joint's *axis frame*: joint i's
frame turned by a constant A_i whose third column is axis_i, so that the joint turns about z
(the motion subspace is S = e_z) and R_i = E_i Rot(z, q_i) with E_i = A_{i−1}ᵀ rotation_i A_i
constant (A_0 = 1: the base frame is the base's). Spatial vectors are (angular; linear) at the
frame's origin, in its axes; a spatial inertia is the blocks [[Ī, H], [Hᵀ, M]] (n = Ī ω + H v,
f = Hᵀ ω + M v), Ī and M symmetric.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rafnn_cli.sim.specs import SerialChain as SerialChain  # re-exported: the chain's arrays

# The packed vector: n; per joint the constants (E row-major 9, p 3, mass 1, h = mass · com 3,
# Ī about the joint's origin 6 as 00 01 02 11 12 22); gravity (3, base frame); per joint the
# workspace (R row-major 9, the velocity-product acceleration c's four non-zero entries 4, the
# link's bias force 6 (Newton–Euler: its force), U = I^A S 6, 1/D 1, u 1).
_CONSTANTS = 22
_WORKSPACE = 27
_R, _C, _PA, _U, _INVERSE_D, _TORQUE = 0, 9, 13, 19, 25, 26


def packed_size(n_joints: int) -> int:
    """The length of :func:`pack`'s vector for an ``n_joints`` chain."""
    return 1 + _CONSTANTS * n_joints + 3 + _WORKSPACE * n_joints


def axis_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit ``axis`` (the identity for z): the first column
    is the coordinate axis least aligned with ``axis``, made orthogonal to it."""
    z = np.asarray(axis, dtype=np.float64)
    least = np.zeros(3)
    least[int(np.argmin(np.abs(z)))] = 1.0
    x = least - float(least @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def pack(serial: SerialChain) -> np.ndarray:
    """The chain as the kernels read it (layout above): each joint's pose and link in its axis frame."""
    n = serial.n_joints
    vector = np.zeros(packed_size(n))
    vector[0] = float(n)
    parent = np.eye(3)
    upper = np.triu_indices(3)
    for i in range(n):
        frame = axis_frame(serial.axis[i])
        com = frame.T @ serial.com[i]
        mass = float(serial.mass[i])
        about_origin = frame.T @ serial.inertia[i] @ frame + mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
        at = 1 + _CONSTANTS * i
        vector[at : at + 9] = np.ravel(parent.T @ serial.rotation[i] @ frame)
        vector[at + 9 : at + 12] = parent.T @ serial.translation[i]
        vector[at + 12] = mass
        vector[at + 13 : at + 16] = mass * com
        vector[at + 16 : at + 22] = about_origin[upper]
        parent = frame
    vector[1 + _CONSTANTS * n : 4 + _CONSTANTS * n] = serial.gravity
    return vector


@njit(cache=True, inline="always")
def _workspace(n, i):  # pragma: no cover - compiled
    return 4 + _CONSTANTS * n + _WORKSPACE * i


@njit(cache=True, inline="always", error_model="numpy")
def _joint_rotation(chain, i, angle, work, w):  # pragma: no cover - compiled
    """work[w:w+9] = R_i = E_i Rot(z, angle), row-major; returns it as a tuple."""
    c, s = np.cos(angle), np.sin(angle)
    b = 1 + _CONSTANTS * i
    r = (
        c * chain[b] + s * chain[b + 1],
        c * chain[b + 1] - s * chain[b],
        chain[b + 2],
        c * chain[b + 3] + s * chain[b + 4],
        c * chain[b + 4] - s * chain[b + 3],
        chain[b + 5],
        c * chain[b + 6] + s * chain[b + 7],
        c * chain[b + 7] - s * chain[b + 6],
        chain[b + 8],
    )
    for k in range(9):
        work[w + k] = r[k]
    return r


@njit(cache=True, inline="always", error_model="numpy")
def _into_child(r, p, w0, w1, w2, v0, v1, v2):  # pragma: no cover - compiled
    """A motion (ω; v) at the parent's origin, in its axes, as seen at the child's origin in the
    child's axes: (Rᵀ ω; Rᵀ (v + ω × p))."""
    l0 = v0 + w1 * p[2] - w2 * p[1]
    l1 = v1 + w2 * p[0] - w0 * p[2]
    l2 = v2 + w0 * p[1] - w1 * p[0]
    return (
        r[0] * w0 + r[3] * w1 + r[6] * w2,
        r[1] * w0 + r[4] * w1 + r[7] * w2,
        r[2] * w0 + r[5] * w1 + r[8] * w2,
        r[0] * l0 + r[3] * l1 + r[6] * l2,
        r[1] * l0 + r[4] * l1 + r[7] * l2,
        r[2] * l0 + r[5] * l1 + r[8] * l2,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _into_parent(r, p, n0, n1, n2, f0, f1, f2):  # pragma: no cover - compiled
    """A force (n; f) at the child's origin, in its axes, at the parent's origin in the parent's
    axes: (R n + p × R f; R f)."""
    g0 = r[0] * f0 + r[1] * f1 + r[2] * f2
    g1 = r[3] * f0 + r[4] * f1 + r[5] * f2
    g2 = r[6] * f0 + r[7] * f1 + r[8] * f2
    return (
        r[0] * n0 + r[1] * n1 + r[2] * n2 + p[1] * g2 - p[2] * g1,
        r[3] * n0 + r[4] * n1 + r[5] * n2 + p[2] * g0 - p[0] * g2,
        r[6] * n0 + r[7] * n1 + r[8] * n2 + p[0] * g1 - p[1] * g0,
        g0,
        g1,
        g2,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rigid_force(chain, i, w0, w1, w2, v0, v1, v2):  # pragma: no cover - compiled
    """The link's spatial inertia times a motion (ω; v): (Ī ω + h × v; m v + ω × h)."""
    b = 1 + _CONSTANTS * i
    m, h0, h1, h2 = chain[b + 12], chain[b + 13], chain[b + 14], chain[b + 15]
    i00, i01, i02, i11, i12, i22 = (
        chain[b + 16],
        chain[b + 17],
        chain[b + 18],
        chain[b + 19],
        chain[b + 20],
        chain[b + 21],
    )
    return (
        i00 * w0 + i01 * w1 + i02 * w2 + h1 * v2 - h2 * v1,
        i01 * w0 + i11 * w1 + i12 * w2 + h2 * v0 - h0 * v2,
        i02 * w0 + i12 * w1 + i22 * w2 + h0 * v1 - h1 * v0,
        m * v0 + w1 * h2 - w2 * h1,
        m * v1 + w2 * h0 - w0 * h2,
        m * v2 + w0 * h1 - w1 * h0,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _velocity_product(w0, w1, w2, v0, v1, v2, n0, n1, n2, f0, f1, f2):  # pragma: no cover - compiled
    """(ω; v) ×* (n; f) = (ω × n + v × f; ω × f): the rate of a force carried by a motion."""
    return (
        w1 * n2 - w2 * n1 + v1 * f2 - v2 * f1,
        w2 * n0 - w0 * n2 + v2 * f0 - v0 * f2,
        w0 * n1 - w1 * n0 + v0 * f1 - v1 * f0,
        w1 * f2 - w2 * f1,
        w2 * f0 - w0 * f2,
        w0 * f1 - w1 * f0,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rotate_symmetric(r, a00, a01, a02, a11, a12, a22):  # pragma: no cover - compiled
    """R A Rᵀ of a symmetric A, as its upper triangle 00 01 02 11 12 22."""
    t00 = r[0] * a00 + r[1] * a01 + r[2] * a02
    t01 = r[0] * a01 + r[1] * a11 + r[2] * a12
    t02 = r[0] * a02 + r[1] * a12 + r[2] * a22
    t10 = r[3] * a00 + r[4] * a01 + r[5] * a02
    t11 = r[3] * a01 + r[4] * a11 + r[5] * a12
    t12 = r[3] * a02 + r[4] * a12 + r[5] * a22
    t20 = r[6] * a00 + r[7] * a01 + r[8] * a02
    t21 = r[6] * a01 + r[7] * a11 + r[8] * a12
    t22 = r[6] * a02 + r[7] * a12 + r[8] * a22
    return (
        t00 * r[0] + t01 * r[1] + t02 * r[2],
        t00 * r[3] + t01 * r[4] + t02 * r[5],
        t00 * r[6] + t01 * r[7] + t02 * r[8],
        t10 * r[3] + t11 * r[4] + t12 * r[5],
        t10 * r[6] + t11 * r[7] + t12 * r[8],
        t20 * r[6] + t21 * r[7] + t22 * r[8],
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rotate_planar_symmetric(r, a00, a01, a11):  # pragma: no cover - compiled
    """R A Rᵀ of a symmetric A whose third row and column are zero, as its upper triangle."""
    t00, t01 = r[0] * a00 + r[1] * a01, r[0] * a01 + r[1] * a11
    t10, t11 = r[3] * a00 + r[4] * a01, r[3] * a01 + r[4] * a11
    t20, t21 = r[6] * a00 + r[7] * a01, r[6] * a01 + r[7] * a11
    return (
        t00 * r[0] + t01 * r[1],
        t00 * r[3] + t01 * r[4],
        t00 * r[6] + t01 * r[7],
        t10 * r[3] + t11 * r[4],
        t10 * r[6] + t11 * r[7],
        t20 * r[6] + t21 * r[7],
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rotate_two_rows(r, h):  # pragma: no cover - compiled
    """R H Rᵀ of a 3×3 H whose third row is zero (``h``: its first two rows), row-major."""
    t00 = r[0] * h[0] + r[1] * h[3]
    t01 = r[0] * h[1] + r[1] * h[4]
    t02 = r[0] * h[2] + r[1] * h[5]
    t10 = r[3] * h[0] + r[4] * h[3]
    t11 = r[3] * h[1] + r[4] * h[4]
    t12 = r[3] * h[2] + r[4] * h[5]
    t20 = r[6] * h[0] + r[7] * h[3]
    t21 = r[6] * h[1] + r[7] * h[4]
    t22 = r[6] * h[2] + r[7] * h[5]
    return (
        t00 * r[0] + t01 * r[1] + t02 * r[2],
        t00 * r[3] + t01 * r[4] + t02 * r[5],
        t00 * r[6] + t01 * r[7] + t02 * r[8],
        t10 * r[0] + t11 * r[1] + t12 * r[2],
        t10 * r[3] + t11 * r[4] + t12 * r[5],
        t10 * r[6] + t11 * r[7] + t12 * r[8],
        t20 * r[0] + t21 * r[1] + t22 * r[2],
        t20 * r[3] + t21 * r[4] + t22 * r[5],
        t20 * r[6] + t21 * r[7] + t22 * r[8],
    )


@njit(cache=True, inline="always", error_model="numpy")
def _to_parent(r, p, s, h, m):  # pragma: no cover - compiled
    """A child's articulated inertia I^a (its axes, its origin) in the parent's axes about the
    parent's origin: rotated by R, then moved by p (with P = p×: H' = H + P M,
    Ī' = Ī − H P − (H P)ᵀ − P M P). I^a S = 0, so Ī's third row and column and H's third row are
    zero: ``s`` is Ī's 00 01 11, ``h`` H's first two rows, ``m`` M's upper triangle. Returns
    (Ī', H', M') as 6, 9 and 6 entries."""
    s00, s01, s02, s11, s12, s22 = _rotate_planar_symmetric(r, s[0], s[1], s[2])
    m00, m01, m02, m11, m12, m22 = _rotate_symmetric(r, m[0], m[1], m[2], m[3], m[4], m[5])
    h00, h01, h02, h10, h11, h12, h20, h21, h22 = _rotate_two_rows(r, h)
    p0, p1, p2 = p
    # P M (M symmetric)
    a00, a01, a02 = p1 * m02 - p2 * m01, p1 * m12 - p2 * m11, p1 * m22 - p2 * m12
    a10, a11, a12 = p2 * m00 - p0 * m02, p2 * m01 - p0 * m12, p2 * m02 - p0 * m22
    a20, a21, a22 = p0 * m01 - p1 * m00, p0 * m11 - p1 * m01, p0 * m12 - p1 * m02
    # H P
    b00, b01, b02 = h01 * p2 - h02 * p1, h02 * p0 - h00 * p2, h00 * p1 - h01 * p0
    b10, b11, b12 = h11 * p2 - h12 * p1, h12 * p0 - h10 * p2, h10 * p1 - h11 * p0
    b20, b21, b22 = h21 * p2 - h22 * p1, h22 * p0 - h20 * p2, h20 * p1 - h21 * p0
    # P M P, upper triangle
    c00 = a01 * p2 - a02 * p1
    c01 = a02 * p0 - a00 * p2
    c02 = a00 * p1 - a01 * p0
    c11 = a12 * p0 - a10 * p2
    c12 = a10 * p1 - a11 * p0
    c22 = a20 * p1 - a21 * p0
    return (
        (
            s00 - 2.0 * b00 - c00,
            s01 - b01 - b10 - c01,
            s02 - b02 - b20 - c02,
            s11 - 2.0 * b11 - c11,
            s12 - b12 - b21 - c12,
            s22 - 2.0 * b22 - c22,
        ),
        (h00 + a00, h01 + a01, h02 + a02, h10 + a10, h11 + a11, h12 + a12, h20 + a20, h21 + a21, h22 + a22),
        (m00, m01, m02, m11, m12, m22),
    )


@njit(cache=True, inline="always")
def _triple(vector, at):  # pragma: no cover - compiled
    return (vector[at], vector[at + 1], vector[at + 2])


@njit(cache=True, inline="always")
def _stored_rotation(work, w):  # pragma: no cover - compiled
    return (
        work[w], work[w + 1], work[w + 2], work[w + 3], work[w + 4],
        work[w + 5], work[w + 6], work[w + 7], work[w + 8],
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def forward_dynamics(chain, q, qd, tau, out_qdd):  # pragma: no cover - compiled
    """q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)) by the articulated-body algorithm, over :func:`pack`'s
    ``chain`` (its workspace written). ``tau`` and ``out_qdd`` may be one array. Returns 0, or 1
    when an articulated inertia about a joint axis is not positive (q̈ not defined)."""
    n = q.shape[0]
    # outward: joint rotations, velocities, velocity-product accelerations c and each link's
    # bias force (the velocity product of its momentum)
    for i in range(n):  # the rotations first: the sines and cosines do not wait on the recursion
        _joint_rotation(chain, i, q[i], chain, _workspace(n, i))
    w0 = w1 = w2 = v0 = v1 = v2 = 0.0
    for i in range(n):
        w = _workspace(n, i)
        b = 1 + _CONSTANTS * i
        r = _stored_rotation(chain, w)
        w0, w1, w2, v0, v1, v2 = _into_child(r, _triple(chain, b + 9), w0, w1, w2, v0, v1, v2)
        w2 += qd[i]
        chain[w + _C] = w1 * qd[i]
        chain[w + _C + 1] = -w0 * qd[i]
        chain[w + _C + 2] = v1 * qd[i]
        chain[w + _C + 3] = -v0 * qd[i]
        n0, n1, n2, f0, f1, f2 = _rigid_force(chain, i, w0, w1, w2, v0, v1, v2)
        bias = _velocity_product(w0, w1, w2, v0, v1, v2, n0, n1, n2, f0, f1, f2)
        for k in range(6):
            chain[w + _PA + k] = bias[k]
    # inward: each joint's articulated inertia (its link's plus what its child passes on) and bias
    # force; less what the joint takes, both pass to the parent (one child per link: carried here)
    zero = 0.0
    passed_s = (zero, zero, zero, zero, zero, zero)
    passed_m = passed_s
    passed_f = passed_s
    passed_h = (zero, zero, zero, zero, zero, zero, zero, zero, zero)
    for i in range(n - 1, -1, -1):
        w = _workspace(n, i)
        b = 1 + _CONSTANTS * i
        mass, h0, h1, h2 = chain[b + 12], chain[b + 13], chain[b + 14], chain[b + 15]
        s = (
            chain[b + 16] + passed_s[0], chain[b + 17] + passed_s[1], chain[b + 18] + passed_s[2],
            chain[b + 19] + passed_s[3], chain[b + 20] + passed_s[4], chain[b + 21] + passed_s[5],
        )  # fmt: skip
        h = (
            passed_h[0], passed_h[1] - h2, passed_h[2] + h1,
            passed_h[3] + h2, passed_h[4], passed_h[5] - h0,
            passed_h[6] - h1, passed_h[7] + h0, passed_h[8],
        )  # fmt: skip  # H = h× (n = h × v) plus the child's
        m = (
            passed_m[0] + mass, passed_m[1], passed_m[2], passed_m[3] + mass, passed_m[4], passed_m[5] + mass,
        )  # fmt: skip
        bias = (
            chain[w + _PA] + passed_f[0], chain[w + _PA + 1] + passed_f[1], chain[w + _PA + 2] + passed_f[2],
            chain[w + _PA + 3] + passed_f[3], chain[w + _PA + 4] + passed_f[4], chain[w + _PA + 5] + passed_f[5],
        )  # fmt: skip
        # U = I^A S = (Ī[:, 2]; H[2, :]), D = Sᵀ U, u = τ − Sᵀ p^A
        t0, t1, t2, t3, t4, t5 = s[2], s[4], s[5], h[6], h[7], h[8]
        if not t2 > 0.0:
            return 1
        inverse_d = 1.0 / t2
        u = tau[i] - bias[2]
        chain[w + _U] = t0
        chain[w + _U + 1] = t1
        chain[w + _U + 2] = t2
        chain[w + _U + 3] = t3
        chain[w + _U + 4] = t4
        chain[w + _U + 5] = t5
        chain[w + _INVERSE_D] = inverse_d
        chain[w + _TORQUE] = u
        if i == 0:
            break
        # I^a = I^A − U Uᵀ / D: I^a S = 0, so Ī^a's third row and column and H^a's third row are zero
        k0, k1, k3, k4, k5 = t0 * inverse_d, t1 * inverse_d, t3 * inverse_d, t4 * inverse_d, t5 * inverse_d
        ia = (s[0] - t0 * k0, s[1] - t0 * k1, s[3] - t1 * k1)
        ha = (h[0] - t0 * k3, h[1] - t0 * k4, h[2] - t0 * k5, h[3] - t1 * k3, h[4] - t1 * k4, h[5] - t1 * k5)
        ma = (m[0] - t3 * k3, m[1] - t3 * k4, m[2] - t3 * k5, m[3] - t4 * k4, m[4] - t4 * k5, m[5] - t5 * k5)
        # p^a = p^A + I^a c + U u / D (c's angular and linear z are zero; Sᵀ p^a = τ)
        ca0, ca1, cl0, cl1 = chain[w + _C], chain[w + _C + 1], chain[w + _C + 2], chain[w + _C + 3]
        ud = u * inverse_d
        n0 = bias[0] + ia[0] * ca0 + ia[1] * ca1 + ha[0] * cl0 + ha[1] * cl1 + t0 * ud
        n1 = bias[1] + ia[1] * ca0 + ia[2] * ca1 + ha[3] * cl0 + ha[4] * cl1 + t1 * ud
        n2 = tau[i]
        f0 = bias[3] + ha[0] * ca0 + ha[3] * ca1 + ma[0] * cl0 + ma[1] * cl1 + t3 * ud
        f1 = bias[4] + ha[1] * ca0 + ha[4] * ca1 + ma[1] * cl0 + ma[3] * cl1 + t4 * ud
        f2 = bias[5] + ha[2] * ca0 + ha[5] * ca1 + ma[2] * cl0 + ma[4] * cl1 + t5 * ud
        r = _stored_rotation(chain, w)
        p = _triple(chain, b + 9)
        passed_f = _into_parent(r, p, n0, n1, n2, f0, f1, f2)
        passed_s, passed_h, passed_m = _to_parent(r, p, ia, ha, ma)
    # outward: accelerations (the base's is −gravity: gravity acts on every link)
    g = 1 + _CONSTANTS * n
    a0, a1, a2, l0, l1, l2 = 0.0, 0.0, 0.0, -chain[g], -chain[g + 1], -chain[g + 2]
    for i in range(n):
        w = _workspace(n, i)
        b = 1 + _CONSTANTS * i
        r = _stored_rotation(chain, w)
        a0, a1, a2, l0, l1, l2 = _into_child(r, _triple(chain, b + 9), a0, a1, a2, l0, l1, l2)
        a0 += chain[w + _C]
        a1 += chain[w + _C + 1]
        l0 += chain[w + _C + 2]
        l1 += chain[w + _C + 3]
        u = w + _U
        along = chain[u] * a0 + chain[u + 1] * a1 + chain[u + 2] * a2
        along += chain[u + 3] * l0 + chain[u + 4] * l1 + chain[u + 5] * l2
        qdd = (chain[w + _TORQUE] - along) * chain[w + _INVERSE_D]
        out_qdd[i] = qdd
        a2 += qdd
    return 0


@njit(cache=True, error_model="numpy")
def _newton_euler(chain, q, qd, qdd, gravity, out_tau):  # pragma: no cover - compiled
    """τ of the chain moving with (q, q̇, q̈), gravity times ``gravity`` (0 or 1) acting."""
    n = q.shape[0]
    g = 1 + _CONSTANTS * n
    w0 = w1 = w2 = v0 = v1 = v2 = 0.0
    a0, a1, a2 = 0.0, 0.0, 0.0
    l0, l1, l2 = -gravity * chain[g], -gravity * chain[g + 1], -gravity * chain[g + 2]
    for i in range(n):
        _joint_rotation(chain, i, q[i], chain, _workspace(n, i))
    for i in range(n):
        w = _workspace(n, i)
        b = 1 + _CONSTANTS * i
        r = _stored_rotation(chain, w)
        p = _triple(chain, b + 9)
        w0, w1, w2, v0, v1, v2 = _into_child(r, p, w0, w1, w2, v0, v1, v2)
        a0, a1, a2, l0, l1, l2 = _into_child(r, p, a0, a1, a2, l0, l1, l2)
        w2 += qd[i]
        # a_i = X a_{i−1} + S q̈ + v_i × S q̇
        a0 += w1 * qd[i]
        a1 -= w0 * qd[i]
        a2 += qdd[i]
        l0 += v1 * qd[i]
        l1 -= v0 * qd[i]
        n0, n1, n2, f0, f1, f2 = _rigid_force(chain, i, w0, w1, w2, v0, v1, v2)
        bias = _velocity_product(w0, w1, w2, v0, v1, v2, n0, n1, n2, f0, f1, f2)
        inertial = _rigid_force(chain, i, a0, a1, a2, l0, l1, l2)
        for k in range(6):
            chain[w + _PA + k] = inertial[k] + bias[k]
    zero = 0.0
    passed = (zero, zero, zero, zero, zero, zero)  # the child's force on the link, carried inward
    for i in range(n - 1, -1, -1):
        w = _workspace(n, i)
        f = (
            chain[w + _PA] + passed[0], chain[w + _PA + 1] + passed[1], chain[w + _PA + 2] + passed[2],
            chain[w + _PA + 3] + passed[3], chain[w + _PA + 4] + passed[4], chain[w + _PA + 5] + passed[5],
        )  # fmt: skip
        out_tau[i] = f[2]
        if i > 0:
            r = _stored_rotation(chain, w)
            passed = _into_parent(r, _triple(chain, 1 + _CONSTANTS * i + 9), f[0], f[1], f[2], f[3], f[4], f[5])


@njit(cache=True, error_model="numpy")
def inverse_dynamics(chain, q, qd, qdd, out_tau):  # pragma: no cover - compiled
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (recursive Newton–Euler) over :func:`pack`'s ``chain``."""
    _newton_euler(chain, q, qd, qdd, 1.0, out_tau)


@njit(cache=True, error_model="numpy")
def mass_matrix(chain, q, out):  # pragma: no cover - compiled
    """M(q), column j the torques of q̈ = e_j at rest without gravity."""
    n = q.shape[0]
    zero = np.zeros(n)
    unit = np.zeros(n)
    column = np.empty(n)
    for j in range(n):
        unit[j] = 1.0
        _newton_euler(chain, q, zero, unit, 0.0, column)
        unit[j] = 0.0
        for i in range(n):
            out[i, j] = column[i]
