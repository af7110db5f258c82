"""Fig. 7 as a block diagram of the loop a case simulates, labelled with the case's own values.

The paper's Fig. 7 is a photograph of its test rig. What this project can show instead is the
loop it actually runs (``simulate.py``): reference → controller sampled at the case's rate →
zero-order hold → actuator limit → dead zone (d_r, d_l) → the arm with its payload, friction and
external torques (τ0, the injected d_e from its onset) → sensors (noise, quantisation) → back to
the controller. :func:`block_labels` reads every number from the :class:`~rafnn_cli.config.Case`;
the drawing itself is ``templates/blockdiagram.svg.j2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from rafnn_cli.config import Case
from rafnn_cli.sim.specs import MinimumJerkReference, MultisineReference, Reference, SineReference, planar_arm

DISPLAY_NAMES = {"tau0": "τ0", "d_e": "d_e"}
METHOD_NAMES = {"ros34pw2": "ROS34PW2", "rosenbrock23": "Rosenbrock 2(3)", "dopri5": "DOPRI5"}
"""The continuous integrator's display name, from the case's ``[integrator] method``."""


def _numbers(values: Sequence[float], unit: str = "") -> str:
    """``5.4 / 4.4 / 2`` — or one number when every joint has the same value."""
    texts = [f"{value:g}" for value in values]
    text = texts[0] if len(set(texts)) == 1 else " / ".join(texts)
    return f"{text} {unit}".rstrip()


def _period(rate: float) -> str:
    period = 1.0 / rate
    return f"{period * 1e3:g} ms" if period >= 1e-3 else f"{period * 1e6:g} µs"


@dataclass(frozen=True)
class BlockLabels:
    """The text of every block of the diagram, for one case."""

    diagram_id: str
    case_title: str
    reference: str
    controllers: str
    sample_rate: str
    hold: str
    limit: str
    dead_zone: str
    arm: str
    masses: str
    friction: str
    integration: str
    base_disturbance: str
    injected_disturbance: str
    sensor_noise: str
    quantisation: str


def _disturbance_text(case: Case, injected: bool) -> str:
    texts = []
    for item in case.spec.disturbances:
        if (item.onset > 0.0) != injected:
            continue
        phase = f" + {item.phase:g}" if item.phase else ""
        omega = "π" if math.isclose(item.angular_frequency, math.pi) else f"{item.angular_frequency:g}"
        when = f", t ≥ {item.onset:g} s" if item.onset > 0 else ""
        name = DISPLAY_NAMES.get(item.name, item.name)
        texts.append(f"{name} = {_numbers(item.amplitude)} sin({omega} t{phase}) N m{when}")
    return "; ".join(texts) if texts else ("d_e: none" if injected else "τ0: none")


def reference_label(reference: Reference) -> str:
    """The reference block's text: the formula of a sine, or what kind of reference and its numbers."""
    if isinstance(reference, SineReference):
        offset = "" if not any(reference.offset) else f"{_numbers(reference.offset)} + "
        return f"q_d = {offset}{_numbers(reference.amplitude)} sin(2π·{_numbers(reference.frequency)} t) rad"
    if isinstance(reference, MultisineReference):
        counts = _numbers([len([t for t in terms if t[0] != 0.0]) for terms in reference.terms])
        offset = "" if not any(reference.offset) else f"{_numbers(reference.offset)} rad + "
        return f"q_d = {offset}a sum of {counts} sines per joint"
    if isinstance(reference, MinimumJerkReference):
        stops = f" via {len(reference.waypoints)} waypoint{'s' if len(reference.waypoints) != 1 else ''}"
        end = reference.start_time + reference.duration
        return (
            f"q_d: minimum jerk {_numbers(reference.start)} → {_numbers(reference.goal)} rad"
            f"{stops if reference.waypoints else ''}, t = {reference.start_time:g}–{end:g} s"
        )
    return f"q_d: {reference.source or 'a trajectory file'}, {len(reference.time)} samples splined"


def block_labels(case: Case, controllers: Sequence[str], diagram_id: str) -> BlockLabels:
    """The labels of ``case``'s loop; ``controllers`` are the names shown in the controller block."""
    spec = case.spec
    arm = planar_arm(spec.arm, "the block diagram")
    payload = _numbers(case.payload, "kg") if any(case.payload) else "none"
    limit = _numbers(spec.torque_limit, "N m") if all(map(math.isfinite, spec.torque_limit)) else "none"
    sensor = spec.sensor
    noise = (
        f"σ_q = {sensor.position_noise:g} rad, σ_q̇ = {sensor.velocity_noise:g} rad/s"
        if sensor.position_noise or sensor.velocity_noise
        else "noise: off"
    )
    quantisation = (
        f"encoder {sensor.encoder_resolution:g} rad/count" if sensor.encoder_resolution else "quantisation: off"
    )
    if spec.continuous:  # one ODE: no sample-and-hold, an error-controlled step
        tolerances = spec.tolerances
        sample_rate, hold = "continuous (no sampling)", "u not held: one ODE"
        method = METHOD_NAMES.get(tolerances.method, tolerances.method)
        integration = f"{method}, rtol {tolerances.rtol:g}, atol {tolerances.atol:g}"
    else:
        step = 1.0 / (spec.control_rate * spec.plant_substeps)
        sample_rate = f"sampled at {spec.control_rate:g} Hz (T = {_period(spec.control_rate)})"
        hold = f"u held for T = {_period(spec.control_rate)}"
        integration = f"RK4, h = {_period(1.0 / step)}"
    return BlockLabels(
        diagram_id=diagram_id,
        case_title=case.title,
        reference=reference_label(spec.reference),
        controllers=" / ".join(controllers),
        sample_rate=sample_rate,
        hold=hold,
        limit=f"|u| ≤ {limit}",
        dead_zone=f"d_r = {_numbers(arm.deadzone_right)}, d_l = {_numbers(arm.deadzone_left)} N m",
        arm=f"l = {_numbers(arm.lengths, 'm')}",
        masses=f"m = {_numbers(arm.masses, 'kg')} (payload {payload})",
        friction=f"F = {_numbers(arm.viscous_friction)} q̇ + {_numbers(arm.coulomb_friction)} sgn(q̇)",
        integration=integration,
        base_disturbance=_disturbance_text(case, injected=False),
        injected_disturbance=_disturbance_text(case, injected=True),
        sensor_noise=noise,
        quantisation=quantisation,
    )


def world_block_labels(cases: Sequence[Case], controllers: Sequence[str], diagram_id: str) -> BlockLabels:
    """One diagram for the loop of several cases of one world (same time model and robot): the
    first case's labels, with each other case's payload and injected disturbance named by case."""
    if not cases:
        raise ValueError("world_block_labels needs at least one case")
    labels = block_labels(cases[0], controllers, diagram_id)
    base = planar_arm(cases[0].spec.arm, "the block diagram")
    masses = f"m = {_numbers(base.masses, 'kg')}" if not any(cases[0].payload) else labels.masses
    masses += "".join(f"; + {_numbers(c.payload, 'kg')} ({c.name})" for c in cases[1:] if any(c.payload))
    injected = [
        f"{_disturbance_text(c, injected=True)} ({c.name})"
        for c in cases
        if any(item.onset > 0.0 for item in c.spec.disturbances)
    ]
    names = ", ".join(c.name for c in cases)
    return replace(
        labels,
        case_title=f"{names}",
        masses=masses,
        injected_disturbance="; ".join(injected) if injected else labels.injected_disturbance,
    )


def render_block_diagram(environment, labels: BlockLabels) -> str:  # environment: jinja2.Environment
    """The ``<svg>`` of the diagram (``templates/blockdiagram.svg.j2``)."""
    return environment.get_template("blockdiagram.svg.j2").render(d=labels)
