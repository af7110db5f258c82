"""``rafnn sampled-limit``: the largest total z2 gain a sampled loop tolerates, for a robot and rate."""

from __future__ import annotations

from rafnn_cli._output import OutputFormat, Progress, emit
from rafnn_cli.errors import InputError


def sampled_limit(*, robot: str, rate: float, shape: str | None, output_format: OutputFormat, quiet: bool) -> None:
    """The largest total z2 gain a sampled loop tolerates (a designer's number for a gain file)."""
    from rafnn_cli.analysis.sampled_limit import scaled_limit
    from rafnn_cli.config import load_robot

    if not rate > 0:
        raise InputError("--rate", f"must be > 0 (got {rate:g})")
    try:
        values = [1.0, 1.0, 1.0] if shape is None else [float(v) for v in shape.split(",")]
    except ValueError:
        raise InputError("--shape", f"must be 3 comma-separated numbers (got {shape!r})") from None
    if len(values) != 3 or not all(v > 0 for v in values):
        raise InputError("--shape", f"must be 3 numbers > 0 (got {shape!r})")
    from rafnn_cli.sim.specs import ArmParameters

    arm, _, _ = load_robot(robot)
    if not isinstance(arm, ArmParameters):
        raise InputError("--robot", f"{robot}: sampled-limit searches the paper's planar arm's poses, not a URDF chain")
    Progress(quiet)(f"sampled-limit: searching the poses of {robot}")
    limit = scaled_limit(arm, 1.0 / rate, values)
    result = {
        "robot": robot,
        "rate": rate,
        "control_period": limit.control_period,
        "shape": list(limit.shape),
        "eigenvalue_max": limit.eigenvalue_max,
        "worst_q": [0.0, limit.worst_q2, limit.worst_q3],
        "scale": limit.scale,
        "limit": list(limit.limit),
    }
    lines = [
        f"{robot} at {rate:g} Hz (T = {limit.control_period:g} s), gain shape {', '.join(f'{v:g}' for v in values)}:",
        f"  max over q of lambda_max(G^1/2 M(q)^-1 G^1/2) = {limit.eigenvalue_max:.6g} "
        f"at q2 = {limit.worst_q2:.4g}, q3 = {limit.worst_q3:.4g} rad",
        f"  stable while T lambda_max < 2: largest scale s = {limit.scale:.6g}",
        "  total z2 gain limit per joint [N m s/rad]: " + ", ".join(f"{v:.6g}" for v in limit.limit),
    ]
    emit(output_format, json=lambda: result, text=lambda: "\n".join(lines))
