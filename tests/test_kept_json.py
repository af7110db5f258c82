"""The self-verifying cache documents behind the metrics, figure and rate-study caches."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rafnn_cli._kept_json import KeptJson, canonical_json_sha256, compact_json_sha256, text_sha256

KEPT = KeptJson("test.kept/1", key_field="key", body_field="body", body_type=list, digest=compact_json_sha256)


def test_a_written_body_reads_back_under_its_key(tmp_path: Path) -> None:
    path = tmp_path / "a.json"
    KEPT.write(path, "k1", [["x", 1.5], ["y", [1, 2]]])
    assert KEPT.read(path, "k1") == [["x", 1.5], ["y", [1, 2]]]
    document = json.loads(path.read_text())
    assert list(document) == ["format", "key", "sha256", "body"]  # the documents' field order
    assert document["sha256"] == compact_json_sha256(document["body"])
    assert path.read_text().endswith("}\n")


def _rewrite(path: Path, **changes: object) -> None:
    document = json.loads(path.read_text())
    document.update(changes)
    path.write_text(json.dumps(document))


@pytest.mark.parametrize(
    "damage",
    [
        {"format": "test.kept/0"},  # another version of the format
        {"key": "k2"},  # another key's document under this name
        {"body": [["x", 2.5]]},  # the body edited, its sha256 not
        {"sha256": "0" * 64},
        {"body": "not a list"},  # the body's type
    ],
    ids=["format", "key", "body-edited", "sha256", "body-type"],
)
def test_a_document_that_does_not_verify_reads_as_not_kept(tmp_path: Path, damage: dict[str, object]) -> None:
    path = tmp_path / "a.json"
    KEPT.write(path, "k1", [["x", 1.5]])
    if damage.get("body") == "not a list":  # a consistent document whose body is of the wrong type
        damage = {"body": "not a list", "sha256": compact_json_sha256("not a list")}
    _rewrite(path, **damage)
    assert KEPT.read(path, "k1") is None


@pytest.mark.parametrize("text", ["", "{", "[]", "3", '"text"', '{"format": "test.kept/1"}'])
def test_unreadable_documents_read_as_not_kept(tmp_path: Path, text: str) -> None:
    path = tmp_path / "a.json"
    path.write_text(text)
    assert KEPT.read(path, "k1") is None
    assert KEPT.read(tmp_path / "missing.json", "k1") is None


def test_the_digests_are_of_the_documented_json_forms() -> None:
    value = {"b": 1, "a": [1.5, None]}
    assert text_sha256("abc") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"  # FIPS 180-2
    assert compact_json_sha256(value) == text_sha256('{"b":1,"a":[1.5,null]}')
    assert canonical_json_sha256(value) == text_sha256('{"a":[1.5,null],"b":1}')
    with pytest.raises(ValueError):
        canonical_json_sha256({"a": float("nan")})


def test_indent_and_ascii_follow_the_cache_kind(tmp_path: Path) -> None:
    wide = KeptJson("t/1", key_field="config_hash", body_field="svg", body_type=str, digest=text_sha256, indent=1,
                    ensure_ascii=False)  # fmt: skip
    path = tmp_path / "b.json"
    wide.write(path, "h", "<svg>µ</svg>")
    text = path.read_text(encoding="utf-8")
    assert "µ" in text and "\n " in text
    assert wide.read(path, "h") == "<svg>µ</svg>"


def test_cache_documents_are_not_fsynced_but_user_files_are(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A cache document is renamed into place without fsync (a torn one does not verify: it is
    computed again); a file a user keeps is fsynced, file and folder."""
    import os

    from rafnn_cli import _atomic

    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda descriptor: (synced.append(descriptor), real(descriptor))[1])
    KEPT.write(tmp_path / "kept.json", "k1", [1, 2])
    assert synced == [] and KEPT.read(tmp_path / "kept.json", "k1") == [1, 2]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # nothing half-written left
    _atomic.write_text(tmp_path / "report.json", "{}\n")
    assert len(synced) == 2  # the file, then its folder
