"""docs/reference.md is generated from the code and data: it must be current."""

from __future__ import annotations

from pathlib import Path

from rafnn_cli import reference_doc

DOC = Path(__file__).resolve().parent.parent / "docs" / "reference.md"


def test_reference_doc_is_current() -> None:
    assert DOC.read_text(encoding="utf-8") == reference_doc.render(), (
        "docs/reference.md is stale: run `python -m rafnn_cli.reference_doc > docs/reference.md`"
    )


def test_reference_doc_covers_the_papers_known_problems() -> None:
    text = reference_doc.render()
    for topic in ("Coriolis", "Dead-zone", "FNN input", "k_m", "PID"):
        assert topic in text, topic
    assert "`window.rms_error`" in text and "`/joint_states`" in text
