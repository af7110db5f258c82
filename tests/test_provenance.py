"""Provenance: package versions, git commit, configuration hash."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rafnn_cli import provenance


def test_config_hash_is_stable_across_key_order() -> None:
    first = {"case": "payload", "gains": {"alpha": 0.1, "beta": [1.0, 2.5]}, "seed": 3}
    second = {"seed": 3, "gains": {"beta": (1.0, 2.5), "alpha": 0.1}, "case": "payload"}

    assert provenance.config_hash(first) == provenance.config_hash(second)


def test_config_hash_is_sha256_of_canonical_json() -> None:
    value = {"b": "x", "a": [0.1, 1, 1e-05, True, None], "c": {"é": 2.5}}
    canonical = '{"a":[0.1,1,1e-05,true,null],"b":"x","c":{"é":2.5}}'  # sorted keys, floats as repr

    assert provenance.config_hash(value) == hashlib.sha256(canonical.encode()).hexdigest()


@pytest.mark.parametrize(
    "changed",
    [
        {"seed": 4, "gains": {"alpha": 0.1}},
        {"seed": 3, "gains": {"alpha": 0.1 + 1e-16 * 2}},
        {"seed": 3, "gains": {"alpha": 0.1, "extra": None}},
        {"seed": 3.0, "gains": {"alpha": 0.1}},
    ],
)
def test_config_hash_differs_for_different_values(changed: dict[str, object]) -> None:
    assert provenance.config_hash({"seed": 3, "gains": {"alpha": 0.1}}) != provenance.config_hash(changed)


def test_config_hash_accepts_numpy_and_paths() -> None:
    plain = provenance.config_hash({"x": [1.5, 2.0], "n": 3, "p": "data/a.toml"})
    with_numpy = provenance.config_hash({"x": np.array([1.5, 2.0]), "n": np.int64(3), "p": Path("data/a.toml")})

    assert plain == with_numpy


def test_config_hash_refuses_what_it_cannot_canonicalise() -> None:
    with pytest.raises(TypeError, match="keys must be strings"):
        provenance.config_hash({1: "a"})
    with pytest.raises(TypeError, match="set"):
        provenance.config_hash({"a": {1, 2}})


def test_package_versions_names_every_package_and_python() -> None:
    versions = provenance.package_versions()

    assert list(versions) == [*provenance.REPORTED_PACKAGES, "python"]
    assert versions["mcap"] == "1.6.0"
    assert versions["python"] == ".".join(map(str, sys.version_info[:3]))


def test_package_versions_imports_no_heavy_package() -> None:
    code = (
        "import sys; from rafnn_cli import provenance; provenance.package_versions(); "
        "heavy = [m for m in ('numpy', 'polars', 'optuna', 'matplotlib', 'scipy', 'numba') if m in sys.modules]; "
        "print(heavy)"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True)

    assert result.stdout.strip() == "[]"


def test_git_commit_of_this_checkout(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")

    commit = provenance.git_commit(root)

    assert commit is not None
    assert commit.removesuffix("-dirty") == head.stdout.strip()


def test_git_commit_outside_git_is_none(tmp_path: Path) -> None:
    assert provenance.git_commit(tmp_path) is None


def test_git_commit_asks_git_once_per_directory(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    calls: list[list[str]] = []

    def fake_run(command: list[str], **_kwargs: object) -> subprocess.CompletedProcess[str]:
        calls.append(command)
        return subprocess.CompletedProcess(command, 0, stdout="f" * 40 + "-dirty\n", stderr="")

    provenance._cached_git_commit.cache_clear()
    monkeypatch.setattr(provenance.subprocess, "run", fake_run)
    try:
        assert provenance.git_commit(tmp_path) == "f" * 40 + "-dirty"
        assert provenance.git_commit(tmp_path) == "f" * 40 + "-dirty"
    finally:
        provenance._cached_git_commit.cache_clear()
    assert len(calls) == 1


def test_git_commit_never_raises_when_git_is_missing(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def missing(*_args: object, **_kwargs: object) -> None:
        raise FileNotFoundError("git")

    provenance._cached_git_commit.cache_clear()
    monkeypatch.setattr(provenance.subprocess, "run", missing)
    try:
        assert provenance.git_commit(tmp_path) is None
    finally:
        provenance._cached_git_commit.cache_clear()
