"""numba's kernel cache is keyed by the kernels' sources: an edit of a module a cached kernel calls
(which numba's own stamp check misses) lands in another cache directory."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import rafnn_cli
from rafnn_cli import _kernel_cache

PACKAGE = Path(rafnn_cli.__file__).parent


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    root = tmp_path / "rafnn_cli"
    for package in _kernel_cache.KERNEL_PACKAGES:
        shutil.copytree(PACKAGE / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(PACKAGE / "cli.py", root / "cli.py")
    return root


def test_editing_a_called_module_changes_the_cache_directory(package_copy: Path, tmp_path: Path) -> None:
    home = tmp_path / "cache"
    before = _kernel_cache.kernel_cache_dir(package_copy, "1.0", home)
    assert before == _kernel_cache.kernel_cache_dir(package_copy, "1.0", home)  # stable
    assert before.parent == home / "rafnn" / "numba"
    # sim/arm.py defines the plant the loop of sim/sampled.py inlines; numba's cache of the loop
    # checks only sampled.py's stamp, so this edit is the one it would miss
    arm = package_copy / "sim" / "arm.py"
    arm.write_text(arm.read_text().replace("P_GRAVITY = 6", "P_GRAVITY = 6  # edited"))
    assert _kernel_cache.kernel_cache_dir(package_copy, "1.0", home) != before


def test_a_constant_module_and_a_new_file_count_too(package_copy: Path, tmp_path: Path) -> None:
    before = _kernel_cache.source_hash(package_copy)
    layout = package_copy / "controllers" / "rafnn.py"  # layout constants compiled into the kernels
    layout.write_text(layout.read_text() + "\n# edited\n")
    edited = _kernel_cache.source_hash(package_copy)
    assert edited != before
    (package_copy / "sim" / "extra.py").write_text("X = 1\n")
    assert _kernel_cache.source_hash(package_copy) != edited


def test_modules_without_kernels_and_the_version(package_copy: Path, tmp_path: Path) -> None:
    home = tmp_path / "cache"
    before = _kernel_cache.kernel_cache_dir(package_copy, "1.0", home)
    cli = package_copy / "cli.py"
    cli.write_text(cli.read_text() + "\n# edited\n")  # no kernel: no recompilation for it
    assert _kernel_cache.kernel_cache_dir(package_copy, "1.0", home) == before
    assert _kernel_cache.kernel_cache_dir(package_copy, "1.1", home) != before


def test_configure_keeps_a_users_directory_and_recomputes_its_own(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/the/user/chose")
    monkeypatch.delenv("RAFNN_NUMBA_CACHE_DIR", raising=False)
    assert _kernel_cache.configure("1.0") is None
    assert os.environ["NUMBA_CACHE_DIR"] == "/somewhere/the/user/chose"
    # a value rafnn set in a parent process (other sources, maybe) is recomputed, not inherited
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/parent/rafnn/numba/0.0-0000")
    monkeypatch.setenv("RAFNN_NUMBA_CACHE_DIR", "/parent/rafnn/numba/0.0-0000")
    directory = _kernel_cache.configure("1.0")
    assert directory == _kernel_cache.kernel_cache_dir(PACKAGE, "1.0", tmp_path)
    assert os.environ["NUMBA_CACHE_DIR"] == str(directory)


_PROBE = """
import json, os
import rafnn_cli
from numba.core import config
from rafnn_cli.sim import arm  # lazily compiled kernels: importing compiles nothing
print(json.dumps({"env": os.environ["NUMBA_CACHE_DIR"], "config": config.CACHE_DIR,
                  "kernel": arm.mass_matrix._cache._cache_path}))
"""


def test_a_fresh_process_caches_kernels_under_the_source_keyed_directory(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "RAFNN_NUMBA_CACHE_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    completed = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env, check=True, timeout=300
    )
    found = json.loads(completed.stdout)
    expected = str(_kernel_cache.kernel_cache_dir(PACKAGE, rafnn_cli.__version__, tmp_path))
    assert found["env"] == found["config"] == expected
    assert Path(found["kernel"]).is_relative_to(expected)
