"""Gain sets for PID, NN and RAFNN derived from a robot's nominal model by one stated rule.

    python -m rafnn_cli.gain_rules --robot panda    # writes data/gains/{pid,nn,rafnn}/panda.toml

The rule treats each joint as a double integrator with the inertia the joint sees at the
robot's posture, m_j = M_jj(q₀) (the nominal robot, no payload, gravity and friction left to the
controller), and places its closed-loop poles at a bandwidth ω with damping ζ:

- PID: the poles of m s³ + K_d s² + K_p s + K_i at s² + 2ζω s + ω² and an integral pole
  s = −ω_i (ω_i = ω / INTEGRAL_RATIO)::

      K_d = m (2ζω + ω_i),  K_p = m (ω² + 2ζω ω_i),  K_i = m ω² ω_i

  ``output_limit`` is the case's torque limit per joint; ``integral_limit`` the default set's.
- RAFNN and NN: the linear part of the law, τ = K z2 + z1 with z2 = ė + λ e, is the PD
  part of those poles (K ė + λK e = m (2ζω ė + ω² e), the z1 term adding 1 N m/rad)::

      K = 2ζω m,  λ = ω / (2ζ)

  The FNN's and the RBF network's input scales are the ranges of the reference the case
  tracks, as the paper's arm's sets read theirs (q: |q₀| + A, q̇ and α1: A·2πf, α̇1: A·(2πf)²),
  and RAFNN's bound on the sliding gain is the default set's share of the paper arm's torque
  limit, of the robot's smallest. Every other key is the controller's default set's, a joint
  vector by its first joint's value (one number: every joint).

The inputs come from the robot's nominal case (``<robot>-nominal``; the paper's arm:
``simulation``): the robot without payload, q₀ = the reference's offset, the reference's
amplitude A and frequency f, the torque limit. Numbers are written to
:data:`SIGNIFICANT_DIGITS` significant digits; the file's header names the rule and its inputs.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rafnn_cli._atomic import write_text
from rafnn_cli._resources import resource_dir
from rafnn_cli._tables import one_per_group
from rafnn_cli.config import Case, known_cases, load_case, load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.runner import build_controller
from rafnn_cli.sim.specs import Arm, ArmParameters, SineReference

BANDWIDTH = 20.0
"""ω [rad/s], the closed loop's bandwidth: 6 times the robots' 0.5-Hz references, 3 times the paper's 1 Hz."""
DAMPING = 1.0
"""ζ: critically damped."""
INTEGRAL_RATIO = 4.0
"""ω / ω_i: the integral pole a quarter of the bandwidth, so the integral removes steady loads
(gravity, Coulomb friction) without moving the PD poles much."""
SIGNIFICANT_DIGITS = 4
CONTROLLERS = ("pid", "nn", "rafnn")
NOMINAL_CASES: Mapping[str, str] = {"paper-3link": "simulation"}
"""A robot's nominal case when it is not ``<robot>-nominal``."""


@dataclass(frozen=True)
class RuleInputs:
    """What the rule reads from a robot's nominal case."""

    robot: str
    case: str
    posture: tuple[float, ...]  # q₀ [rad]
    inertia: tuple[float, ...]  # m_j = M_jj(q₀) [kg m²]
    amplitude: tuple[float, ...]  # A [rad]
    frequency: tuple[float, ...]  # f [Hz]
    torque_limit: tuple[float, ...]  # [N m]


def nominal_case(robot: str) -> str:
    """The name of ``robot``'s nominal case; an :class:`InputError` naming ``--robot`` when there is none."""
    name = NOMINAL_CASES.get(robot, f"{robot}-nominal")
    cases = known_cases()
    if name not in cases:
        robots = sorted(
            {*NOMINAL_CASES, *(case.removesuffix("-nominal") for case in cases if case.endswith("-nominal"))}
        )
        raise InputError("--robot", f"{robot!r} has no nominal case {name!r} (robots: {', '.join(robots)})")
    return name


def mass_matrix(arm: Arm, q: Sequence[float]) -> np.ndarray:
    """M(q) of the paper's arm (``sim/arm.py``) or of a serial chain (``sim/chain.py``)."""
    position = np.ascontiguousarray(q, dtype=np.float64)
    out = np.empty((len(position), len(position)))
    if isinstance(arm, ArmParameters):
        from rafnn_cli.sim import arm as paper_arm

        paper_arm.mass_matrix(position, paper_arm.plant_vector(arm), out)
    else:
        from rafnn_cli.sim import chain

        chain.mass_matrix(chain.pack(arm.chain), np.ascontiguousarray(position, dtype=np.float64), out)
    return out


def rule_inputs(case: Case, robot: str) -> RuleInputs:
    """The rule's inputs from ``case`` (the robot's nominal case)."""
    spec = case.spec
    reference = spec.reference
    if not isinstance(reference, SineReference):
        raise InputError(f"{case.source}: reference", "the gain rule reads a sine reference's amplitude and frequency")
    posture = tuple(float(x) for x in reference.offset)
    inertia = np.diag(mass_matrix(case.unloaded_arm, posture))
    return RuleInputs(
        robot=robot,
        case=case.name,
        posture=posture,
        inertia=tuple(float(m) for m in inertia),
        amplitude=tuple(float(a) for a in reference.amplitude),
        frequency=tuple(float(f) for f in reference.frequency),
        torque_limit=tuple(float(t) for t in spec.torque_limit),
    )


def rounded(value: float) -> float:
    """``value`` to :data:`SIGNIFICANT_DIGITS` significant digits."""
    if value == 0.0:
        return 0.0
    return float(f"{value:.{SIGNIFICANT_DIGITS}g}")


def _vector(values: Sequence[float] | np.ndarray) -> list[float]:
    return [rounded(float(v)) for v in values]


def pid_gains(inputs: RuleInputs) -> dict[str, Any]:
    m = np.asarray(inputs.inertia)
    w, z, wi = BANDWIDTH, DAMPING, BANDWIDTH / INTEGRAL_RATIO
    default = load_gain_set("pid").table
    return {
        "proportional": _vector(m * (w**2 + 2 * z * w * wi)),
        "integral": _vector(m * w**2 * wi),
        "derivative": _vector(m * (2 * z * w + wi)),
        "output_limit": _vector(inputs.torque_limit),
        "integral_limit": default["integral_limit"],
    }


def backstepping_gains(inputs: RuleInputs) -> dict[str, Any]:
    m = np.asarray(inputs.inertia)
    return {"lambda1": rounded(BANDWIDTH / (2 * DAMPING)), "lambda2": _vector(2 * DAMPING * BANDWIDTH * m)}


def input_scales(inputs: RuleInputs) -> list[float]:
    """[q, q̇, α1, α̇1] of every joint, group-major: the reference's ranges."""
    amplitude, rate = np.asarray(inputs.amplitude), 2 * math.pi * np.asarray(inputs.frequency)
    position = np.abs(np.asarray(inputs.posture)) + amplitude
    velocity = amplitude * rate
    return _vector(np.concatenate([position, velocity, velocity, amplitude * rate**2]))


def _defaults(controller: str) -> dict[str, Any]:
    """The controller's default gains, every joint vector cut to its first joint's value."""
    built = build_controller(load_gain_set(controller))
    table = one_per_group(built.gains_table(), type(built).gains_model)
    return {key: value for key, value in table.items() if key != "controller"}


def nn_gains(inputs: RuleInputs) -> dict[str, Any]:
    table = _defaults("nn")
    table["backstepping"] = backstepping_gains(inputs)
    table["network"] = {**table["network"], "input_scale": input_scales(inputs)}
    return table


def rafnn_gains(inputs: RuleInputs) -> dict[str, Any]:
    table = _defaults("rafnn")
    if table["fnn"]["inputs"] != "model":
        raise ValueError("the rule's input scales are the model inputs [q, qd, alpha1, alpha1_dot]")
    table["backstepping"] = backstepping_gains(inputs)
    table["fnn"] = {**table["fnn"], "input_scale": input_scales(inputs)}
    paper_limit = min(load_case("simulation").spec.torque_limit)
    share = table["robust"]["sliding_gain_max"] / paper_limit
    table["robust"] = {**table["robust"], "sliding_gain_max": rounded(share * min(inputs.torque_limit))}
    return table


GAINS = {"pid": pid_gains, "nn": nn_gains, "rafnn": rafnn_gains}
DESCRIPTIONS = {
    "pid": "PID per joint from the robot's nominal model (gain rule: bandwidth {w:g} rad/s, damping {z:g})",
    "nn": "RBF-NN adaptive backstepping, linear part from the robot's nominal model (gain rule: {w:g} rad/s, {z:g})",
    "rafnn": "RAFNN, linear part and input scales from the robot's nominal model (gain rule: {w:g} rad/s, {z:g})",
}


def _numbers(values: Sequence[float]) -> str:
    return ", ".join(f"{rounded(v):g}" for v in values)


def header(controller: str, inputs: RuleInputs) -> list[str]:
    """The file's comment: the rule and its inputs."""
    lines = [
        f"Gains for {inputs.robot}, derived by `python -m rafnn_cli.gain_rules --robot {inputs.robot}`",
        '(rafnn_cli/gain_rules.py, docs/controllers.md "Gain sets from a robot\'s nominal model"): generated, not',
        "tuned; edit the rule or its inputs and run the command again, not this file.",
        "Rule: each joint a double integrator with inertia m_j = M_jj(q0) (nominal robot, no payload),",
        f"closed-loop bandwidth w = {BANDWIDTH:g} rad/s, damping z = {DAMPING:g}.",
    ]
    if controller == "pid":
        lines += [
            f"  K_d = m (2 z w + w_i), K_p = m (w^2 + 2 z w w_i), K_i = m w^2 w_i, w_i = w / {INTEGRAL_RATIO:g};",
            "  output_limit = the case's torque limit; integral_limit as data/gains/pid/default.toml.",
        ]
    else:
        lines += [
            "  K = 2 z w m, lambda = w / (2 z): the linear part K z2 + z1 is the PD part of those poles;",
            "  input_scale = the reference's ranges [|q0| + A, A 2 pi f, A 2 pi f, A (2 pi f)^2] per joint;",
        ]
        if controller == "rafnn":
            lines += [
                "  sliding_gain_max = default.toml's share of the paper arm's torque limit, of the smallest here;"
            ]
        lines += [f"  every other key as data/gains/{controller}/default.toml (a joint vector: its joint-1 value)."]
    lines += [
        f"Inputs, from the case {inputs.case!r}:",
        f"  q0 (the reference's offset) = [{_numbers(inputs.posture)}] rad",
        f"  m_j = M_jj(q0) = [{_numbers(inputs.inertia)}] kg m^2",
        f"  A = [{_numbers(inputs.amplitude)}] rad, f = [{_numbers(inputs.frequency)}] Hz",
        f"  torque limit = [{_numbers(inputs.torque_limit)}] N m",
    ]
    return lines


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        if len(value) == 1:  # a one-entry joint vector: one number, every joint
            return _toml_value(value[0])
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def gain_file_text(controller: str, inputs: RuleInputs) -> str:
    """The gain file the rule gives for ``controller`` on the robot of ``inputs``."""
    table = GAINS[controller](inputs)
    lines = [f"# {line}" for line in header(controller, inputs)]
    lines += [f"controller = {_toml_value(controller)}"]
    lines += [f"description = {_toml_value(DESCRIPTIONS[controller].format(w=BANDWIDTH, z=DAMPING))}"]
    lines += [f"{key} = {_toml_value(value)}" for key, value in table.items() if not isinstance(value, Mapping)]
    for key, value in table.items():
        if isinstance(value, Mapping):
            lines += ["", f"[{key}]", *(f"{k} = {_toml_value(v)}" for k, v in value.items())]
    return "\n".join(lines) + "\n"


def gain_files(robot: str) -> dict[Path, str]:
    """Each controller's gain file for ``robot`` (``data/gains/<controller>/<robot>.toml``) and its text."""
    inputs = rule_inputs(load_case(nominal_case(robot)), robot)
    folder = resource_dir("data") / "gains"
    return {folder / controller / f"{robot}.toml": gain_file_text(controller, inputs) for controller in CONTROLLERS}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rafnn_cli.gain_rules", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", action="append", required=True, help="a robot with a nominal case (repeatable)")
    args = parser.parse_args(argv)
    try:
        files = {path: text for robot in args.robot for path, text in gain_files(robot).items()}
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for path, text in files.items():
        write_text(path, text)
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
