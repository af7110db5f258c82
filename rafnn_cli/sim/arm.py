"""The paper's 3-link manipulator (section 4.1): M, C, G, friction, dead zone, forward dynamics.

Point masses at the link tips, relative joint angles measured from the downward vertical
(q = 0 hangs straight down). M and G are the paper's printed expressions; C is *not* the
printed matrix (which is wrong, see docs/reading-of-the-paper.md) but the Christoffel form
derived from M:

    c_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i

Every function is a numba kernel that writes into caller-owned arrays, so the closed loop
allocates nothing per step. The plant parameters travel as one flat float64 vector whose
layout is given by the ``P_*`` indices below (built by :func:`plant_vector`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli.sim.specs import ArmParameters

N_JOINTS = 3

# Layout of the flat plant-parameter vector (values per joint where noted).
P_MASS = 0  # m1, m2, m3 [kg] (link masses plus payload)
P_LENGTH = 3  # l1, l2, l3 [m]
P_GRAVITY = 6  # g [m/s^2]
P_VISCOUS = 7  # viscous friction per joint [N m s/rad]
P_COULOMB = 10  # Coulomb friction per joint [N m]
P_DEADZONE_RIGHT = 13  # d_r per joint [N m]
P_DEADZONE_LEFT = 16  # d_l per joint [N m]
P_SIZE = 19


def plant_vector(arm: ArmParameters) -> np.ndarray:
    """Pack ``arm`` into the flat float64 vector the kernels read (layout ``P_*``)."""
    vector = np.empty(P_SIZE)
    vector[P_MASS : P_MASS + 3] = arm.masses
    vector[P_LENGTH : P_LENGTH + 3] = arm.lengths
    vector[P_GRAVITY] = arm.gravity
    vector[P_VISCOUS : P_VISCOUS + 3] = arm.viscous_friction
    vector[P_COULOMB : P_COULOMB + 3] = arm.coulomb_friction
    vector[P_DEADZONE_RIGHT : P_DEADZONE_RIGHT + 3] = arm.deadzone_right
    vector[P_DEADZONE_LEFT : P_DEADZONE_LEFT + 3] = arm.deadzone_left
    return vector


@njit(inline="always", cache=True, error_model="numpy")
def _mass_entries(c2: float, c3: float, c23: float, p: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """(M11, M12, M13, M22, M23, M33) of section 4.1 from cos q2, cos q3, cos(q2 + q3)."""
    m1, m2, m3 = p[P_MASS], p[P_MASS + 1], p[P_MASS + 2]
    l1, l2, l3 = p[P_LENGTH], p[P_LENGTH + 1], p[P_LENGTH + 2]
    m23 = m2 + m3
    m11 = (
        (m1 + m23) * l1 * l1
        + m23 * l2 * l2
        + m3 * l3 * l3
        + 2.0 * m23 * l1 * l2 * c2
        + 2.0 * m3 * l1 * l3 * c23
        + 2.0 * m3 * l2 * l3 * c3
    )
    m12 = m23 * l2 * l2 + m3 * l3 * l3 + m23 * l1 * l2 * c2 + m3 * l1 * l3 * c23 + 2.0 * m3 * l2 * l3 * c3
    m13 = m3 * l3 * l3 + m3 * l1 * l3 * c23 + m3 * l2 * l3 * c3
    m22 = m23 * l2 * l2 + m3 * l3 * l3 + 2.0 * m3 * l2 * l3 * c3
    m23_entry = m3 * l3 * l3 + m3 * l2 * l3 * c3
    m33 = m3 * l3 * l3
    return m11, m12, m13, m22, m23_entry, m33


@njit(inline="always", cache=True, error_model="numpy")
def _mass_partial_entries(
    s2: float, s3: float, s23: float, p: np.ndarray
) -> tuple[float, float, float, float, float, float, float, float]:
    """The non-zero entries of dM/dq2 (11, 12, 13) and dM/dq3 (11, 12, 13, 22, 23).

    M depends on q2 and q3 only, and dM/dq2 has no entries in rows/columns 2-3.
    """
    m2, m3 = p[P_MASS + 1], p[P_MASS + 2]
    l1, l2, l3 = p[P_LENGTH], p[P_LENGTH + 1], p[P_LENGTH + 2]
    m23 = m2 + m3
    a12 = l1 * l2 * s2
    a13 = l1 * l3 * s23
    a23 = l2 * l3 * s3
    return (
        -2.0 * m23 * a12 - 2.0 * m3 * a13,  # dM11/dq2
        -m23 * a12 - m3 * a13,  # dM12/dq2
        -m3 * a13,  # dM13/dq2
        -2.0 * m3 * a13 - 2.0 * m3 * a23,  # dM11/dq3
        -m3 * a13 - 2.0 * m3 * a23,  # dM12/dq3
        -m3 * a13 - m3 * a23,  # dM13/dq3
        -2.0 * m3 * a23,  # dM22/dq3
        -m3 * a23,  # dM23/dq3
    )


@njit(inline="always", cache=True, error_model="numpy")
def _gravity_entries(s1: float, s12: float, s123: float, p: np.ndarray) -> tuple[float, float, float]:
    """(G1, G2, G3) as printed, from sin q1, sin(q1 + q2), sin(q1 + q2 + q3)."""
    m1, m2, m3 = p[P_MASS], p[P_MASS + 1], p[P_MASS + 2]
    l1, l2, l3 = p[P_LENGTH], p[P_LENGTH + 1], p[P_LENGTH + 2]
    g = p[P_GRAVITY]
    g3 = m3 * g * l3 * s123
    g2 = (m2 + m3) * g * l2 * s12 + g3
    return (m1 + m2 + m3) * g * l1 * s1 + g2, g2, g3


@njit(inline="always", cache=True, error_model="numpy")
def _coriolis_entries(
    partials: tuple[float, float, float, float, float, float, float, float], w1: float, w2: float, w3: float
) -> tuple[float, float, float]:
    """C(q, qd) qd from the Christoffel form, using that only dM/dq2 and dM/dq3 are non-zero.

    (C qd)_k = sum_i qd_i (dM/dq_i qd)_k - 1/2 qd^T (dM/dq_k) qd.
    """
    a11, a12, a13, b11, b12, b13, b22, b23 = partials
    # v2 = dM/dq2 qd, v3 = dM/dq3 qd
    v2_0 = a11 * w1 + a12 * w2 + a13 * w3
    v2_1 = a12 * w1
    v2_2 = a13 * w1
    v3_0 = b11 * w1 + b12 * w2 + b13 * w3
    v3_1 = b12 * w1 + b22 * w2 + b23 * w3
    v3_2 = b13 * w1 + b23 * w2
    h0 = w2 * v2_0 + w3 * v3_0
    h1 = w2 * v2_1 + w3 * v3_1 - 0.5 * (w1 * v2_0 + w2 * v2_1 + w3 * v2_2)
    h2 = w2 * v2_2 + w3 * v3_2 - 0.5 * (w1 * v3_0 + w2 * v3_1 + w3 * v3_2)
    return h0, h1, h2


@njit(cache=True, error_model="numpy")
def mass_matrix(q: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """M(q), 3x3 symmetric positive definite [kg m^2], as printed in section 4.1."""
    m11, m12, m13, m22, m23, m33 = _mass_entries(math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2]), p)
    out[0, 0], out[0, 1], out[0, 2] = m11, m12, m13
    out[1, 0], out[1, 1], out[1, 2] = m12, m22, m23
    out[2, 0], out[2, 1], out[2, 2] = m13, m23, m33


@njit(cache=True, error_model="numpy")
def mass_matrix_partials(q: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """dM/dq_i for i = 1..3 into ``out[i]`` (3x3x3)."""
    a11, a12, a13, b11, b12, b13, b22, b23 = _mass_partial_entries(
        math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2]), p
    )
    out[:, :, :] = 0.0
    out[1, 0, 0], out[1, 0, 1], out[1, 0, 2] = a11, a12, a13
    out[1, 1, 0], out[1, 2, 0] = a12, a13
    out[2, 0, 0], out[2, 0, 1], out[2, 0, 2] = b11, b12, b13
    out[2, 1, 0], out[2, 1, 1], out[2, 1, 2] = b12, b22, b23
    out[2, 2, 0], out[2, 2, 1] = b13, b23


@njit(cache=True, error_model="numpy")
def coriolis_matrix(q: np.ndarray, qd: np.ndarray, p: np.ndarray, dm: np.ndarray, out: np.ndarray) -> None:
    """C(q, qd) by Christoffel symbols of the first kind; ``dm`` is 3x3x3 scratch."""
    mass_matrix_partials(q, p, dm)
    for k in range(3):
        for j in range(3):
            total = 0.0
            for i in range(3):
                total += 0.5 * (dm[i, k, j] + dm[j, k, i] - dm[k, i, j]) * qd[i]
            out[k, j] = total


@njit(cache=True, error_model="numpy")
def coriolis_vector(q: np.ndarray, qd: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """C(q, qd) qd [N m]."""
    partials = _mass_partial_entries(math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2]), p)
    out[0], out[1], out[2] = _coriolis_entries(partials, qd[0], qd[1], qd[2])


@njit(cache=True, error_model="numpy")
def gravity_vector(q: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """G(q) [N m] as printed (angles from the downward vertical, hence +sin)."""
    out[0], out[1], out[2] = _gravity_entries(math.sin(q[0]), math.sin(q[0] + q[1]), math.sin(q[0] + q[1] + q[2]), p)


@njit(inline="always", cache=True, error_model="numpy")
def _friction(velocity: float, p: np.ndarray, j: int) -> float:
    """F_j(qd) = viscous_j qd_j + coulomb_j sign(qd_j) [N m] (paper: 5 qd + 0.3 sign(qd))."""
    return p[P_VISCOUS + j] * velocity + p[P_COULOMB + j] * np.sign(velocity)


@njit(cache=True, error_model="numpy")
def friction_vector(qd: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """F(qd) per joint [N m]."""
    for j in range(3):
        out[j] = _friction(qd[j], p, j)


@njit(inline="always", cache=True, error_model="numpy")
def dead_zone(u: float, right: float, left: float) -> float:
    """Eqs. (7)-(8): tau = u - sat_D(u); zero inside [left, right], shifted outside."""
    if u > right:
        return u - right
    if u < left:
        return u - left
    return 0.0


@njit(cache=True, error_model="numpy")
def kinetic_energy(q: np.ndarray, qd: np.ndarray, p: np.ndarray) -> float:
    """1/2 qd^T M(q) qd [J]."""
    mass = np.empty((3, 3))
    mass_matrix(q, p, mass)
    return 0.5 * (qd @ (mass @ qd))


@njit(cache=True, error_model="numpy")
def potential_energy(q: np.ndarray, p: np.ndarray) -> float:
    """Gravitational energy of the tip masses, zero with the arm hanging down [J]."""
    m1, m2, m3 = p[P_MASS], p[P_MASS + 1], p[P_MASS + 2]
    l1, l2, l3 = p[P_LENGTH], p[P_LENGTH + 1], p[P_LENGTH + 2]
    g = p[P_GRAVITY]
    h1 = l1 * (1.0 - math.cos(q[0]))
    h2 = h1 + l2 * (1.0 - math.cos(q[0] + q[1]))
    h3 = h2 + l3 * (1.0 - math.cos(q[0] + q[1] + q[2]))
    return g * (m1 * h1 + m2 * h2 + m3 * h3)


@njit(inline="always", cache=True, error_model="numpy")
def _solve_symmetric3(
    m11: float, m12: float, m13: float, m22: float, m23: float, m33: float, r1: float, r2: float, r3: float
) -> tuple[float, float, float]:
    """Solve M x = r for a symmetric 3x3 M by its adjugate: one division, a short dependency chain.

    M is the arm's inertia matrix, symmetric positive definite and well conditioned over all
    poses, so the cofactor form is as accurate here as a factorisation (tested against
    numpy.linalg.solve) and several times faster.
    """
    a11 = m22 * m33 - m23 * m23
    a12 = m13 * m23 - m12 * m33
    a13 = m12 * m23 - m13 * m22
    a22 = m11 * m33 - m13 * m13
    a23 = m12 * m13 - m11 * m23
    a33 = m11 * m22 - m12 * m12
    inverse_det = 1.0 / (m11 * a11 + m12 * a12 + m13 * a13)
    return (
        (a11 * r1 + a12 * r2 + a13 * r3) * inverse_det,
        (a12 * r1 + a22 * r2 + a23 * r3) * inverse_det,
        (a13 * r1 + a23 * r2 + a33 * r3) * inverse_det,
    )


@njit(inline="always", cache=True, error_model="numpy")
def _rigid_terms(
    q1: float, q2: float, q3: float, w1: float, w2: float, w3: float, p: np.ndarray
) -> tuple[tuple[float, ...], tuple[float, float, float], tuple[float, float, float]]:
    """M's entries (11, 12, 13, 22, 23, 33), C(q, qd) qd and G(q) at (q, qd), in scalars.

    The trigonometry is evaluated once and shared by M, dM/dq and G.
    """
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    s23 = s2 * c3 + c2 * s3
    c23 = c2 * c3 - s2 * s3
    s123 = s12 * c3 + c12 * s3
    mass = _mass_entries(c2, c3, c23, p)
    coriolis = _coriolis_entries(_mass_partial_entries(s2, s3, s23, p), w1, w2, w3)
    gravity = _gravity_entries(s1, s12, s123, p)
    return mass, coriolis, gravity


@njit(inline="always", cache=True, error_model="numpy")
def acceleration(
    q1: float,
    q2: float,
    q3: float,
    w1: float,
    w2: float,
    w3: float,
    torque1: float,
    torque2: float,
    torque3: float,
    p: np.ndarray,
) -> tuple[float, float, float]:
    """Eq. (1) solved for qdd in scalars: M qdd = torque - C qd - G - F.

    ``torque`` is the net input torque (applied minus external). Scalars in, scalars out: the
    RK4 stages keep everything in registers.
    """
    (m11, m12, m13, m22, m23, m33), (h1, h2, h3), (g1, g2, g3) = _rigid_terms(q1, q2, q3, w1, w2, w3, p)
    r1 = torque1 - h1 - g1 - _friction(w1, p, 0)
    r2 = torque2 - h2 - g2 - _friction(w2, p, 1)
    r3 = torque3 - h3 - g3 - _friction(w3, p, 2)
    return _solve_symmetric3(m11, m12, m13, m22, m23, m33, r1, r2, r3)


@njit(inline="always", cache=True, error_model="numpy")
def rigid_inverse(
    q1: float, q2: float, q3: float, w1: float, w2: float, w3: float, v1: float, v2: float, v3: float, p: np.ndarray
) -> tuple[float, float, float]:
    """M(q) qdd + C(q, qd) qd + G(q) in scalars (no friction): the torque of the motion (q, qd, qdd = v)."""
    (m11, m12, m13, m22, m23, m33), (h1, h2, h3), (g1, g2, g3) = _rigid_terms(q1, q2, q3, w1, w2, w3, p)
    return (
        m11 * v1 + m12 * v2 + m13 * v3 + h1 + g1,
        m12 * v1 + m22 * v2 + m23 * v3 + h2 + g2,
        m13 * v1 + m23 * v2 + m33 * v3 + h3 + g3,
    )


@njit(cache=True, error_model="numpy")
def forward_dynamics(
    q: np.ndarray,
    qd: np.ndarray,
    applied_torque: np.ndarray,
    external_torque: np.ndarray,
    p: np.ndarray,
    out_qdd: np.ndarray,
) -> None:
    """Eq. (1) solved for qdd: M qdd = tau - tau_ext - C qd - G - F (arrays of 3).

    ``external_torque`` is everything external (tau0 and injected d_e), entering with a minus
    sign as tau0 does in (1).
    """
    out_qdd[0], out_qdd[1], out_qdd[2] = acceleration(
        q[0],
        q[1],
        q[2],
        qd[0],
        qd[1],
        qd[2],
        applied_torque[0] - external_torque[0],
        applied_torque[1] - external_torque[1],
        applied_torque[2] - external_torque[2],
        p,
    )
