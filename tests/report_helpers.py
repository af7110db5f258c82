"""A short report pipeline for tests: the paper's layout, 1.5 s runs, a two-rate study."""

from __future__ import annotations

from pathlib import Path

QUICK_PIPELINE = """
[report]
title = "test report"
seed = 0
runs = "{runs}"
duration = 1.5

[report.controllers]
rafnn = "default"
nn = "default"
pid = "default"

[[report.figure]]
number = 6
case = "simulation"
zooms = [[0.0, 1.0]]

[[report.figure]]
number = 9
case = "disturbance"
zooms = [[0.0, 1.0], [0.4, 0.8]]

[report.block_diagram]
number = 7
cases = ["simulation", "disturbance"]

[report.rate_study]
case = "simulation"
controller = "rafnn"
gain_sets = ["default", "paper-literal"]
rates = [1000.0, 2000.0, "continuous"]
duration = 1.5
"""


def write_quick_pipeline(folder: Path, text: str = QUICK_PIPELINE) -> Path:
    """The quick pipeline in ``folder``, its runs under ``folder/runs``; returns its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "quick.toml"
    path.write_text(text.replace("{runs}", str(folder / "runs")), encoding="utf-8")
    return path


WORLDS_PIPELINE_TAIL = """
[report.proof]
case = "simulation"
duration = 60.0

[report.deadzone_ablation]
case = "simulation"
joint = 3
leakages = [0.1, 0.5]

[report.parameters]
gain_sets = ["paper-literal", "paper", "default", "rig-1khz"]
"""


def worlds_pipeline(worlds: tuple[str, ...] = ("paper", "rig")) -> str:
    """The quick pipeline in ``worlds``, with the proof section (its long run 4 x the 1.5 s), the
    dead-zone ablation and the parameters table."""
    listed = ", ".join(f'"{name}"' for name in worlds)
    text = QUICK_PIPELINE.replace("duration = 1.5\n", f"duration = 1.5\nworlds = [{listed}]\n", 1)
    return text + WORLDS_PIPELINE_TAIL
