"""TOML → frozen, validated configuration: cases, robots and gain sets.

A *case* (``pipelines/<name>.toml``) says what is simulated: robot, reference, duration,
control rate, integration, actuator limit, disturbances, payload, sensor model, divergence
bounds, and how its runs are judged (metrics window, claim thresholds, Monte-Carlo ranges).
A *gain set* (``data/gains/<controller>/<name>.toml``) holds one controller's gains. Both are
found by name or taken as a path, and every error names the file, the key and the reason.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, overload

from rafnn_cli._names import checked_name
from rafnn_cli._resources import resource_dir
from rafnn_cli._toml import TableReader, load_toml
from rafnn_cli.case_tables import ClaimsTable, MetricsTable
from rafnn_cli.errors import InputError
from rafnn_cli.sim.specs import (
    CONTINUOUS,
    ArmParameters,
    Disturbance,
    SensorModel,
    SimulationSpec,
    SineReference,
    Tolerances,
    triple,
)

N_JOINTS = 3


def _looks_like_path(value: str) -> bool:
    return value.endswith(".toml") or "/" in value or "\\" in value


def _named_file(value: str, folder: Path, what: str, option: str, known: Callable[[], list[str]] | None = None) -> Path:
    """``value`` as a path if it looks like one, else ``folder/<value>.toml`` — one of ``known()``
    when given (a folder may hold files of another kind: pipelines/ holds the report pipeline)."""
    if _looks_like_path(value):
        path = Path(value)
        if not path.is_file():
            raise InputError(option, f"{what} file {value!r} not found")
        return path
    path = folder / f"{value}.toml"
    names = known() if known is not None else None
    if not path.is_file() or (names is not None and value not in names):
        if names is None:
            names = sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []
        raise InputError(option, f"unknown {what} {value!r} (known: {', '.join(names) or 'none'})")
    return path


def _display(path: Path) -> str:
    """A short, machine-independent name: ``pipelines/x.toml`` for a shipped file, else the
    path relative to the working directory when possible (for messages, logs and reports)."""
    resolved = path.resolve()
    for kind in ("pipelines", "data"):
        try:
            return f"{kind}/{resolved.relative_to(resource_dir(kind).resolve()).as_posix()}"
        except ValueError:
            continue
    try:
        return str(resolved.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """``section.key=value`` (value in TOML syntax: 20, 0.5, [1, 2, 3], "x") → (keys, value)."""
    key, sep, raw = text.partition("=")
    keys = [part.strip() for part in key.split(".")]
    if not sep or not all(keys):
        raise InputError("--set", f"expected section.key=value, got {text!r}")
    try:
        value = tomllib.loads(f"value = {raw.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is taken as a string
    return keys, value


def apply_overrides(document: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``document`` with each ``section.key=value`` override set."""
    result: dict[str, Any] = _deep_copy(document)
    for text in overrides:
        keys, value = parse_override(text)
        target = result
        for key in keys[:-1]:
            child = target.setdefault(key, {})
            if not isinstance(child, dict):
                raise InputError("--set", f"{'.'.join(keys)}: {key!r} is not a table")
            target = child
        target[keys[-1]] = value
    return result


def _deep_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value


# --------------------------------------------------------------------------- robot


def load_robot(value: str) -> tuple[ArmParameters, tuple[str, ...], dict[str, Any]]:
    """A robot file by name (``data/robots``) or path → (parameters, joint names, raw table)."""
    path = _named_file(value, resource_dir("data") / "robots", "robot", "case.robot")
    document = load_toml(path)
    source = _display(path)
    top = TableReader(document, source)
    robot = top.table("robot", required=True)
    robot.text("name", "")
    robot.text("description", "")
    joint_names = robot.names("joint_names", N_JOINTS, ["joint1", "joint2", "joint3"])
    masses = robot.vector("masses", N_JOINTS, positive=True)
    lengths = robot.vector("lengths", N_JOINTS, positive=True)
    gravity = robot.number("gravity", minimum=0.0)
    robot.finish()
    friction = top.table("friction")
    viscous = friction.vector("viscous", N_JOINTS, 0.0, minimum=0.0)
    coulomb = friction.vector("coulomb", N_JOINTS, 0.0, minimum=0.0)
    friction.finish()
    dead = top.table("dead_zone")
    right = dead.vector("right", N_JOINTS, 0.0, minimum=0.0)
    left = dead.vector("left", N_JOINTS, 0.0, maximum=0.0)
    dead.finish()
    top.finish()
    arm = ArmParameters(
        triple(masses), triple(lengths), gravity, triple(viscous), triple(coulomb), triple(right), triple(left)
    )
    return arm, joint_names, document


# --------------------------------------------------------------------------- case


@dataclass(frozen=True)
class Perturbation:
    """Monte-Carlo ranges: each (low, high), drawn uniformly per sample. Scales multiply."""

    mass_scale: tuple[float, float] = (1.0, 1.0)
    payload: tuple[float, float] | None = None  # [kg] per link, replaces the case's payload
    viscous_scale: tuple[float, float] = (1.0, 1.0)
    coulomb_scale: tuple[float, float] = (1.0, 1.0)
    deadzone_scale: tuple[float, float] = (1.0, 1.0)
    position_noise: tuple[float, float] | None = None  # [rad] std, replaces the case's


@dataclass(frozen=True)
class Case:
    """A validated case: the simulation it describes and how its runs are judged."""

    name: str
    title: str
    description: str
    source: str
    spec: SimulationSpec
    payload: tuple[float, ...]
    metrics: Mapping[str, float]
    claims: Mapping[str, Any]
    perturbation: Perturbation
    document: Mapping[str, Any] = field(repr=False)

    @property
    def disturbance_onset(self) -> float | None:
        """Onset of the latest-starting disturbance that starts after t = 0 (the injected one)."""
        onsets = [d.onset for d in self.spec.disturbances if d.onset > 0.0]
        return max(onsets) if onsets else None


def case_path(value: str) -> Path:
    return _named_file(value, resource_dir("pipelines"), "case", "--case", known_cases)


def known_cases() -> list[str]:
    """Names of the shipped case files (those with a [case] table)."""
    names = []
    for path in sorted(resource_dir("pipelines").glob("*.toml")):
        try:
            if "case" in load_toml(path):
                names.append(path.stem)
        except InputError:
            continue
    return names


@overload
def _range(reader: TableReader, key: str, default: tuple[float, float]) -> tuple[float, float]: ...
@overload
def _range(reader: TableReader, key: str, default: None) -> tuple[float, float] | None: ...
def _range(reader: TableReader, key: str, default: tuple[float, float] | None) -> tuple[float, float] | None:
    if not reader.has(key):
        reader.optional_number(key)  # marks the key as known
        return default
    low, high = reader.vector(key, 2, minimum=0.0)
    if high < low:
        raise reader.error(key, f"range is inverted ({low:g} > {high:g})")
    return (low, high)


def load_case(
    value: str,
    overrides: Sequence[str] = (),
    *,
    duration: float | None = None,
    control_rate: float | str | None = None,
) -> Case:
    """Load a case by name or path, apply ``--set`` overrides and the common options."""
    path = case_path(value)
    source = _display(path)
    document = apply_overrides(load_toml(path), overrides)
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise InputError("--duration", f"must be > 0 (got {duration:g})")
        document.setdefault("case", {})["duration"] = duration
    if control_rate is not None:
        document.setdefault("case", {})["control_rate"] = parse_rate_option(control_rate)
    return parse_case(document, source, default_name=path.stem)


def _reference(top: TableReader) -> SineReference:
    """The ``[reference]`` table: q_d(t), a sine per joint."""
    reference = top.table("reference", required=True)
    reference.text("kind", "sine", choices=["sine"])
    sine = SineReference(
        amplitude=reference.vector("amplitude", N_JOINTS),
        frequency=reference.vector("frequency", N_JOINTS, minimum=0.0),
        phase=reference.vector("phase", N_JOINTS, 0.0),
        offset=reference.vector("offset", N_JOINTS, 0.0),
    )
    reference.finish()
    return sine


def _disturbances(top: TableReader) -> tuple[Disturbance, ...]:
    """The ``[[disturbance]]`` tables: injected torques, in file order."""
    disturbances: list[Disturbance] = []
    for item in top.tables("disturbance"):
        disturbances.append(
            Disturbance(
                name=item.text("name", f"disturbance{len(disturbances) + 1}"),
                amplitude=item.vector("amplitude", N_JOINTS),
                angular_frequency=item.number("angular_frequency", minimum=0.0),
                phase=item.number("phase", 0.0),
                onset=item.number("onset", 0.0, minimum=0.0),
            )
        )
        item.finish()
    return tuple(disturbances)


def _sensor(top: TableReader) -> SensorModel:
    """The ``[sensor]`` table: measurement noise and encoder quantisation (all off by default)."""
    sensor_table = top.table("sensor")
    sensor = SensorModel(
        position_noise=sensor_table.number("position_noise", 0.0, minimum=0.0),
        velocity_noise=sensor_table.number("velocity_noise", 0.0, minimum=0.0),
        encoder_resolution=sensor_table.number("encoder_resolution", 0.0, minimum=0.0),
    )
    sensor_table.finish()
    return sensor


def _perturbation(top: TableReader) -> Perturbation:
    """The ``[perturbation]`` table: Monte-Carlo ranges of ``rafnn compare --samples``."""
    spread = top.table("perturbation")
    perturbation = Perturbation(
        mass_scale=_range(spread, "mass_scale", (1.0, 1.0)),
        payload=_range(spread, "payload", None),
        viscous_scale=_range(spread, "viscous_scale", (1.0, 1.0)),
        coulomb_scale=_range(spread, "coulomb_scale", (1.0, 1.0)),
        deadzone_scale=_range(spread, "deadzone_scale", (1.0, 1.0)),
        position_noise=_range(spread, "position_noise", None),
    )
    spread.finish()
    return perturbation


def _robot(robot_name: str, source: str) -> tuple[ArmParameters, tuple[str, ...]]:
    """The arm and joint names of ``case.robot``; an unknown robot names the case file."""
    try:
        arm, joint_names, _ = load_robot(robot_name)
    except InputError as error:
        if error.where == "case.robot":
            raise InputError(f"{source}: case.robot", error.reason) from None
        raise
    return arm, joint_names


def parse_case(document: Mapping[str, Any], source: str, default_name: str = "case") -> Case:
    """Validate a parsed case document."""
    top = TableReader(document, source)
    head = top.table("case", required=True)
    name = checked_name(head.text("name", default_name), head.where("name"), "case name")  # a folder of the store
    title = head.text("title", name)
    description = head.text("description", "")
    robot_name = head.text("robot", "paper-3link")
    duration = head.number("duration", 10.0, positive=True)
    substeps = head.integer("plant_substeps", 1, minimum=1, maximum=1000)
    torque_limit = (
        head.vector("torque_limit", N_JOINTS, positive=True) if head.has("torque_limit") else (math.inf,) * N_JOINTS
    )
    max_error = head.optional_number("max_position_error", positive=True)
    max_torque = head.optional_number("max_desired_torque", positive=True)
    control_rate, log_rate = _time_model_rates(head, duration)
    head.finish()
    tolerances = _tolerances(top)

    sine = _reference(top)
    initial = top.table("initial_state")
    initial_position = initial.vector("position", N_JOINTS, 0.0)
    initial_velocity = initial.vector("velocity", N_JOINTS, 0.0)
    initial.finish()
    payload_table = top.table("payload")
    payload = payload_table.vector("mass", N_JOINTS, 0.0, minimum=0.0)
    payload_table.finish()
    disturbances = _disturbances(top)
    sensor = _sensor(top)
    metrics: dict[str, float] = dataclasses.asdict(top.model("metrics", MetricsTable))
    claims: dict[str, Any] = dataclasses.asdict(top.model("claims", ClaimsTable))
    claims["reference_case"] = claims["reference_case"] or None
    perturbation = _perturbation(top)
    top.finish()

    arm, joint_names = _robot(robot_name, source)
    spec = SimulationSpec(
        arm=arm.with_payload(payload),
        reference=sine,
        duration=duration,
        control_rate=control_rate,
        plant_substeps=substeps,
        torque_limit=torque_limit,
        initial_position=initial_position,
        initial_velocity=initial_velocity,
        disturbances=disturbances,
        sensor=sensor,
        max_position_error=math.inf if max_error is None else max_error,
        max_desired_torque=math.inf if max_torque is None else max_torque,
        joint_names=joint_names,
        log_rate=log_rate,
        tolerances=tolerances,
    )
    return Case(
        name=name,
        title=title,
        description=description,
        source=source,
        spec=spec,
        payload=payload,
        metrics=metrics,
        claims=claims,
        perturbation=perturbation,
        document=document,
    )


def with_spec(case: Case, **changes: Any) -> Case:
    """The same case with some :class:`SimulationSpec` fields replaced (for sweeps, Monte Carlo)."""
    return replace(case, spec=replace(case.spec, **changes))


# --------------------------------------------------------------------------- time model
# The case keys of the time model, in one place: case.control_rate (a rate [Hz] or
# "continuous"), case.log_rate [Hz], and the continuous integrator's [integrator] table.


def parse_rate_option(value: float | str) -> float | str:
    """``--rate``: a rate [Hz] > 0 or ``continuous`` (as the case key takes it)."""
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "continuous":
            return "continuous"
        try:
            value = float(text)
        except ValueError:
            raise InputError("--rate", f"expected a rate in Hz or 'continuous', got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise InputError("--rate", f"must be > 0 (got {value:g})")
    return value


def _time_model_rates(head: TableReader, duration: float) -> tuple[float, float]:
    """(control rate or CONTINUOUS, log rate) from the [case] table, checked against ``duration``."""
    log_rate = head.number("log_rate", 1000.0, positive=True)
    if head.has("control_rate") and isinstance(head.data["control_rate"], str):
        head.text("control_rate", choices=["continuous"])
        control_rate = CONTINUOUS
        samples = duration * log_rate
    else:
        control_rate = head.number("control_rate", 1000.0, positive=True)
        samples = duration * control_rate
        if control_rate > log_rate:
            ratio = control_rate / log_rate
            if abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise head.error(
                    "log_rate", f"control_rate / log_rate must be a whole number (got {control_rate:g} / {log_rate:g})"
                )
            if round(samples) % round(ratio):
                raise head.error("duration", f"{duration:g} s is not a whole number of log periods ({log_rate:g} Hz)")
    rate = "continuous" if control_rate == CONTINUOUS else f"{control_rate:g} Hz"
    if samples < 2:
        raise head.error("duration", f"{duration:g} s at {rate} is fewer than 2 control or log periods")
    if samples > 5e7:
        raise head.error("duration", f"{duration:g} s at {rate} is more than 5e7 control or log periods")
    return control_rate, log_rate


def _tolerances(top: TableReader) -> Tolerances:
    """The continuous integrator's [integrator] table (defaults: :class:`Tolerances`)."""
    table = top.table("integrator")
    default = Tolerances()
    tolerances = Tolerances(
        rtol=table.number("rtol", default.rtol, positive=True, maximum=0.1),
        atol=table.number("atol", default.atol, positive=True),
        max_step=table.number("max_step", default.max_step, positive=True),
        method=table.text("method", default.method, choices=["dopri5", "rosenbrock23", "ros34pw2"]),
    )
    table.finish()
    return tolerances


# --------------------------------------------------------------------------- gain sets


@dataclass(frozen=True)
class GainSet:
    """One controller's gain table, as read from a file."""

    controller: str
    name: str
    source: str
    table: Mapping[str, Any]


def gains_folder(controller: str) -> Path:
    return resource_dir("data") / "gains" / controller


def known_gain_sets(controller: str) -> list[str]:
    folder = gains_folder(controller)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def load_gain_set(controller: str, value: str = "default") -> GainSet:
    """A gain set by name (``data/gains/<controller>/<name>.toml``) or path, for ``controller``."""
    if _looks_like_path(value):
        path = Path(value)
        if not path.is_file():
            raise InputError("--gains", f"gain file {value!r} not found")
    else:
        path = gains_folder(controller) / f"{value}.toml"
        if not path.is_file():
            known = ", ".join(known_gain_sets(controller)) or "none"
            raise InputError("--gains", f"unknown gain set {value!r} for controller {controller} (known: {known})")
    document = load_toml(path)
    source = _display(path)
    named = document.get("controller")
    if named != controller:
        raise InputError(f"{source}: controller", f"this gain file is for {named!r}, not {controller!r}")
    return GainSet(controller=controller, name=path.stem, source=source, table=document)


def gain_file_controller(value: str) -> str | None:
    """The controller a gain *file* names (None for a gain-set name)."""
    if not _looks_like_path(value):
        return None
    path = Path(value)
    if not path.is_file():
        raise InputError("--gains", f"gain file {value!r} not found")
    named = load_toml(path).get("controller")
    if not isinstance(named, str):
        raise InputError(f"{_display(path)}: controller", "missing (a gain file names its controller)")
    return named
