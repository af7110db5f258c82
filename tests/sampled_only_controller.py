"""Test-only controller plug-ins (registered by the tests that need them, never shipped).

* :class:`SampledOnlyController`: a PD law with only the sampled form (no continuous one), to
  check that ``--rate continuous`` refuses it.
* :func:`ramp_kernel`: a kernel whose torque is a known function of time, for hand-checking
  the log's period means.
* :func:`counting_continuous_kernel`: a continuous form that counts its own evaluations;
  :func:`reference_integrating_kernel`: one that integrates the reference acceleration.
* :func:`measuring_continuous_kernel`: one that logs the measured position it is given;
  :func:`quadratic_rate_kernel`: one whose integrated state has the rate c t² (no torque).
* :func:`failing_continuous_kernel`: a continuous form that reports a fault, or commands an
  infinite torque, from a given time on (how the continuous loop stops).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rafnn_cli._tables import Positive, Table
from rafnn_cli.controllers._pid_kernels import pid_step
from rafnn_cli.controllers.base import RATE_SIGNATURE, STEP_SIGNATURE, Controller, ControllerKernel, no_projection


class SampledOnlyGains(Table, frozen=True, kw_only=True):
    gain: Positive  # K_p; K_d = 0.1 K_p


class SampledOnlyController(Controller):
    name = "sampled-only"
    label = "sampled only"
    summary = "test plug-in: a PD law with a sampled form only"
    gains_model = SampledOnlyGains

    def __init__(self, gains: SampledOnlyGains) -> None:
        self.gains = gains
        self.gain = gains.gain

    def kernel(self, n_joints: int, control_period: float, seed: int) -> ControllerKernel:
        ones = np.ones(n_joints)
        packed = np.concatenate([self.gain * ones, 0.0 * ones, 0.1 * self.gain * ones, 300.0 * ones, ones])
        return ControllerKernel(
            step=pid_step,
            gains=packed,
            layout=np.zeros(1, dtype=np.int64),
            initial_state=np.zeros(2 * n_joints),
            adaptation_names=tuple(f"integral_{j + 1}" for j in range(n_joints)),
        )


@njit(STEP_SIGNATURE, cache=True)
def _ramp_step(t, dt, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_desired, out_commanded, out_adaptation):
    """tau_d = gains[0] t, u = tau_d + gains[1] (per joint j: times j + 1); logs t."""
    for j in range(q.shape[0]):
        out_desired[j] = (j + 1) * gains[0] * t
        out_commanded[j] = out_desired[j] + gains[1]
    out_adaptation[0] = t
    return 0


def ramp_kernel(slope: float, offset: float) -> ControllerKernel:
    """tau_d,j = (j + 1) slope t, u_j = tau_d,j + offset, held over each control period."""
    return ControllerKernel(
        step=_ramp_step,
        gains=np.array([slope, offset]),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(1),
        adaptation_names=("time",),
    )


def _continuous_plugin(rate, names: tuple[str, ...], gains=(0.0, 0.0), n_integrated: int = 0) -> ControllerKernel:
    """A test plug-in with a continuous form: ``rate`` (RATE_SIGNATURE), the ramp as its sampled
    step (never run in continuous time), ``n_integrated`` integrated states from 0, no projection."""
    return ControllerKernel(
        step=_ramp_step,
        gains=np.array(gains, dtype=np.float64),
        layout=np.zeros(1, dtype=np.int64),
        initial_state=np.zeros(max(1, n_integrated)),
        adaptation_names=names,
        rate=rate,
        project=no_projection,
        n_integrated=n_integrated,
    )


@njit(RATE_SIGNATURE, cache=True)
def _failing_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """tau_d = 20 (q_ref - q); u = tau_d, or +inf from t >= gains[1]; a fault from t >= gains[0]."""
    for j in range(q.shape[0]):
        out_desired[j] = 20.0 * (q_ref[j] - q[j])
        out_commanded[j] = math.inf if t >= gains[1] else out_desired[j]
    out_adaptation[0] = t
    return 1 if t >= gains[0] else 0


def failing_continuous_kernel(fault_at: float = math.inf, infinite_command_at: float = math.inf) -> ControllerKernel:
    """A continuous form (no integrated state) that fails at the given times (inf: never)."""
    return _continuous_plugin(_failing_rate, ("time",), gains=(fault_at, infinite_command_at))


@njit(RATE_SIGNATURE, cache=True)
def _counting_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """tau_d = u = 20 (q_ref - q); counts its own calls in state[0] (not integrated) and logs the count."""
    for j in range(q.shape[0]):
        out_desired[j] = 20.0 * (q_ref[j] - q[j])
        out_commanded[j] = out_desired[j]
    state[0] += 1.0
    out_adaptation[0] = state[0]
    return 0


def counting_continuous_kernel() -> ControllerKernel:
    """A continuous form that counts how often the integrator evaluates it (its adaptation value)."""
    return _continuous_plugin(_counting_rate, ("evaluations",))


@njit(RATE_SIGNATURE, cache=True)
def _reference_integrating_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """d z_j/dt = qdd_ref of the next joint (j + 1 mod 3): each rate is written before the next
    input is read, so a rate buffer that shares memory with an input would show. A fault when an
    array it is given does not have its documented length (3 joints, 3 states, 3 logged values)."""
    for values in (q, qd, q_ref, qd_ref, qdd_ref, out_rate, out_desired, out_commanded, out_adaptation):
        if values.shape[0] != 3:
            return 1
    for j in range(q.shape[0]):
        out_desired[j] = 20.0 * (q_ref[j] - q[j])
        out_commanded[j] = out_desired[j]
    for j in range(3):
        out_rate[j] = qdd_ref[(j + 1) % 3]
    for j in range(3):
        out_adaptation[j] = state[j]
    return 0


def reference_integrating_kernel() -> ControllerKernel:
    """Three integrated states z_j, z_j' = the reference acceleration of joint j + 1 (mod 3), from 0."""
    return _continuous_plugin(_reference_integrating_rate, ("z1", "z2", "z3"), n_integrated=3)


@njit(RATE_SIGNATURE, cache=True)
def _measuring_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """tau_d = u = 20 (q_ref - q); logs the measured q it is given."""
    for j in range(q.shape[0]):
        out_desired[j] = 20.0 * (q_ref[j] - q[j])
        out_commanded[j] = out_desired[j]
        out_adaptation[j] = q[j]
    return 0


def measuring_continuous_kernel() -> ControllerKernel:
    """A continuous form (no integrated state) whose adaptation values are the measured positions."""
    return _continuous_plugin(_measuring_rate, ("q1_measured", "q2_measured", "q3_measured"))


@njit(RATE_SIGNATURE, cache=True)
def _quadratic_rate(
    t, q, qd, q_ref, qd_ref, qdd_ref, gains, layout, state, out_rate, out_desired, out_commanded, out_adaptation
):
    """tau_d = u = 0; z' = gains[0] t^2; logs z."""
    for j in range(q.shape[0]):
        out_desired[j] = 0.0
        out_commanded[j] = 0.0
    out_rate[0] = gains[0] * t * t
    out_adaptation[0] = state[0]
    return 0


def quadratic_rate_kernel(c: float) -> ControllerKernel:
    """One integrated state z, z' = c t^2 from z = 0, and no torque: an error the integrator's
    estimate makes known (a rate of t alone, outside the plant block)."""
    return _continuous_plugin(_quadratic_rate, ("z",), gains=(c, 0.0), n_integrated=1)
