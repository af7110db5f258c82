"""The case file's tables that say how its runs are judged, each declared once.

A table is a :class:`~rafnn_cli._tables.Table` whose fields carry their type, default and
range together (``Positive = 0.05``); :func:`rafnn_cli._tables.read_table` validates a TOML
table against it (msgspec) with the usual one-line errors. The defaults here are the defaults of
rafnn's metrics and claim settings (``MetricsSettings``, ``ClaimSettings``, ``rafnn metrics``).
Light on purpose (no numpy): the CLI's help text reads the defaults. The case file's other
tables are declared beside the code that builds the simulation from them (``config.CaseFile``).
"""

from __future__ import annotations

from rafnn_cli._tables import NonNegative, Positive, Table


class MetricsTable(Table, frozen=True, kw_only=True):
    """A case's ``[metrics]`` table."""

    window_start: NonNegative = 1.0  # [s] steady-state metrics from here on
    convergence_threshold: Positive = 0.05  # [rad] ‖e‖ must stay below this to count as converged
    cutoff_frequency: Positive = 20.0  # [Hz] torque power above this counts as chattering


class ClaimsTable(Table, frozen=True, kw_only=True):
    """A case's ``[claims]`` table."""

    slightly_affected_max_ratio: Positive = 1.5  # disturbance hurt "slightly": RMS-error ratio ≤ this
    seriously_affected_min_ratio: Positive = 3.0  # "seriously": ratio ≥ this
    reference_case: str | None = None  # none or "": the ratio within the disturbance run; a case: against it


METRICS_DEFAULTS = MetricsTable()
CLAIMS_DEFAULTS = ClaimsTable()
METRICS_METADATA = "metrics"
"""Log metadata key of a run's ``[metrics]`` settings and disturbance onset (``rafnn metrics`` reads them)."""
