"""Progress on stderr: a bar on a terminal, one line per N trials otherwise."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import optuna


class ProgressPrinter:
    """Progress on stderr: a bar redrawn in place on a terminal, else a line every ``every`` trials."""

    def __init__(self, label: str, target: int, write: Callable[[str], None], terminal: bool) -> None:
        self.label = label
        self.target = target
        self.write = write
        self.terminal = terminal
        self.every = max(1, target // 10)
        self._last = -1

    def __call__(self, study: optuna.Study) -> None:
        from optuna.trial import TrialState

        states = [t.state for t in study.get_trials(deepcopy=False)]
        done = states.count(TrialState.COMPLETE)
        if done == self._last:
            return
        others = states.count(TrialState.PRUNED) + states.count(TrialState.FAIL)
        if self.terminal:
            filled = round(30 * min(done, self.target) / self.target)
            bar = "#" * filled + "-" * (30 - filled)
            self.write(f"\r{self.label} [{bar}] {done}/{self.target} complete, {others} pruned/failed")
            if done >= self.target:
                self.write("\n")
        elif done // self.every != self._last // self.every or done >= self.target:
            self.write(f"{self.label}: {done}/{self.target} complete, {others} pruned/failed\n")
        self._last = done
