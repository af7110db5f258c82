"""A study's progress as (complete trials, a note) for a counter the caller displays."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import optuna


class ProgressPrinter:
    """Called with the study after each trial; tells ``update(done, note)`` when a trial completed."""

    def __init__(self, update: Callable[[int, str], None]) -> None:
        self.update = update
        self._last = -1

    def __call__(self, study: optuna.Study) -> None:
        from optuna.trial import TrialState

        states = [t.state for t in study.get_trials(deepcopy=False)]
        done = states.count(TrialState.COMPLETE)
        if done == self._last:
            return
        others = states.count(TrialState.PRUNED) + states.count(TrialState.FAIL)
        self.update(done, f"complete, {others} pruned/failed")
        self._last = done
