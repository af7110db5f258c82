"""`make report` on a fresh clone, timed by step: the install, numba's kernels, the report.

    .venv/bin/python benchmarks/fresh_clone.py [--json FILE] [--keep]

Clones this checkout's HEAD into a temporary folder and runs, there, what `make report` runs
(one call per step, so each is timed): `make setup` split into the packages (pip, from its
cache as the machine has it, called as the Makefile calls it), the kernels
(`python -m rafnn_cli.warm_kernels`) and then `make report`, with an empty numba cache
(``XDG_CACHE_HOME`` pointed at a new folder). Prints
each step's wall and CPU time and the total; ``--json`` also writes them (what
``python -m rafnn_cli.docs_tables --record-fresh-clone`` stores for the README). On a shared
machine compare numbers only side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
PYTHON = sys.executable if sys.version_info >= (3, 11) else "python3.11"


def _timed(arguments: list[str], cwd: Path, environment: dict[str, str]) -> dict[str, float]:
    before = os.times()
    started = time.perf_counter()
    subprocess.run(arguments, cwd=cwd, env=environment, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2)}


def measure(folder: Path) -> dict[str, dict[str, float]]:
    """Each step's wall and CPU seconds, in a clone under ``folder``."""
    clone = folder / "rafnn"
    subprocess.run(["git", "clone", "--quiet", str(HERE), str(clone)], check=True)
    environment = {**os.environ, "XDG_CACHE_HOME": str(folder / "cache"), "PIP_CACHE_DIR": _pip_cache()}
    environment.pop("NUMBA_CACHE_DIR", None)
    environment.pop("RAFNN_NUMBA_CACHE_DIR", None)
    base = sys.base_prefix + "/bin/python3" if sys.prefix != sys.base_prefix else sys.executable
    steps = {
        "venv": [base, "-m", "venv", ".venv"],
        "packages": [
            ".venv/bin/python",
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-compile",
            "-r",
            "requirements.lock",
        ],
        "rafnn": [
            ".venv/bin/python",
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--no-build-isolation",
            "-e",
            ".",
        ],
        "kernels": [".venv/bin/python", "-m", "rafnn_cli.warm_kernels"],
        "report": ["make", "report"],  # the stamp is made first: only the report runs
    }
    times = {}
    for name, arguments in steps.items():
        if name == "report":
            (clone / ".venv" / ".rafnn-installed").touch()
        times[name] = _timed(arguments, clone, environment)
        print(f"{name:9s} {times[name]['wall_s']:8.1f} s wall {times[name]['cpu_s']:8.1f} s CPU", flush=True)
    times["total"] = {key: round(sum(t[key] for t in times.values()), 2) for key in ("wall_s", "cpu_s")}
    print(f"{'total':9s} {times['total']['wall_s']:8.1f} s wall {times['total']['cpu_s']:8.1f} s CPU")
    return times


def _pip_cache() -> str:
    """pip's cache as this user has it (the clone installs from it, as a second install does)."""
    completed = subprocess.run([sys.executable, "-m", "pip", "cache", "dir"], capture_output=True, text=True)
    return completed.stdout.strip() or str(Path.home() / ".cache" / "pip")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the times here")
    parser.add_argument("--keep", action="store_true", help="keep the clone (its folder is printed)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="rafnn-clone-"))
    try:
        times = measure(folder)
    finally:
        if args.keep:
            print(f"clone kept in {folder}", file=sys.stderr)
        else:
            subprocess.run(["rm", "-rf", str(folder)], check=False)
    if args.json is not None:
        args.json.write_text(json.dumps(times, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
