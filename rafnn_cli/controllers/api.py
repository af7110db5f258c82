"""The public API of a controller plug-in: everything a package outside rafnn needs.

A plug-in imports only from here (and, for its tests, :mod:`rafnn_cli.testing`); the modules
these names come from are rafnn's own and may move. ``docs/plugins.md`` walks through a
plug-in, and ``examples/rafnn-pd/`` is one that CI installs and runs.

- :class:`Controller`, :class:`ControllerKernel`, :class:`ControllerSession`: the contract;
- :class:`Table`, :class:`Entries`, :data:`Positive`, :data:`NonNegative`, :data:`NonPositive`,
  :data:`JointVector`, :data:`JointPositive`, :data:`JointNonNegative`: the gain file's
  declaration (a field's type, default and range; a bad value names the file and the key). A
  joint vector holds one number or a list, and :meth:`Controller.joint_vector` sizes it when
  the kernel is made for an n-joint robot (a wrong length names the file, the key, both sizes);
- ``STEP_SIGNATURE``, ``RATE_SIGNATURE``, ``PROJECT_SIGNATURE``, ``no_projection``, ``FAST``:
  the kernels' numba signatures and the value-safe fastmath flags (the signatures load numba on
  first use, so importing this module stays light).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rafnn_cli._tables import Entries, NonNegative, NonPositive, Positive, Table
from rafnn_cli.controllers.base import (
    FAST,
    Controller,
    ControllerKernel,
    ControllerSession,
    JointNonNegative,
    JointPositive,
    JointVector,
)

if TYPE_CHECKING:  # at run time served by __getattr__, so that importing this module loads no numba
    from rafnn_cli.controllers.signatures import PROJECT_SIGNATURE, RATE_SIGNATURE, STEP_SIGNATURE, no_projection

__all__ = [
    "FAST",
    "PROJECT_SIGNATURE",
    "RATE_SIGNATURE",
    "STEP_SIGNATURE",
    "Controller",
    "ControllerKernel",
    "ControllerSession",
    "Entries",
    "JointNonNegative",
    "JointPositive",
    "JointVector",
    "NonNegative",
    "NonPositive",
    "Positive",
    "Table",
    "no_projection",
]

_SIGNATURES = frozenset({"STEP_SIGNATURE", "RATE_SIGNATURE", "PROJECT_SIGNATURE", "no_projection"})


def __getattr__(name: str) -> Any:
    """The numba signatures, loaded on first use."""
    if name in _SIGNATURES:
        from rafnn_cli.controllers import signatures

        return getattr(signatures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
