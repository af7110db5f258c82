"""The docs site's hook renders the reStructuredText left in docstrings (docs/_hooks/rst_roles.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

HOOK = Path(__file__).resolve().parent.parent / "docs" / "_hooks" / "rst_roles.py"


def _clean():
    spec = importlib.util.spec_from_file_location("rst_roles", HOOK)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.clean


def test_roles_keep_their_code_span_and_a_tilde_shortens_the_name() -> None:
    clean = _clean()
    assert clean("a :class:<code>Controller</code> b") == "a <code>Controller</code> b"
    assert clean(":class:<code>~rafnn_cli.errors.InputError</code>") == "<code>InputError</code>"
    assert (
        clean(":mod:<code>rafnn_cli.controllers.signatures</code>") == "<code>rafnn_cli.controllers.signatures</code>"
    )


def test_a_literal_blocks_double_colon_becomes_one() -> None:
    clean = _clean()
    assert clean("<p>The kernel signature::</p>") == "<p>The kernel signature:</p>"
    assert clean("<p>a::b</p>") == "<p>a::b</p>"
