"""MkDocs hook: the reStructuredText left in rafnn's docstrings, rendered as plain Markdown would.

The docstrings use Sphinx roles (``:class:`~rafnn_cli.x.Y```) and ``::`` before a literal block;
mkdocstrings renders them as text. This hook, run on every page's HTML, drops the role (keeping
the code span, with a ``~`` name shortened to its last part) and turns a paragraph's closing
``::`` into ``:``.
"""

from __future__ import annotations

import re
from typing import Any

ROLE = re.compile(r":(?:class|func|meth|attr|data|mod|exc|obj|const|py:\w+):(<code>)(~?)([^<]*)(</code>)")
LITERAL_BLOCK_COLONS = re.compile(r"::(</p>)")


def _role(match: re.Match[str]) -> str:
    name = match[3].rsplit(".", 1)[-1] if match[2] else match[3]
    return f"{match[1]}{name}{match[4]}"


def clean(html: str) -> str:
    """``html`` without Sphinx roles and with single colons before literal blocks."""
    return LITERAL_BLOCK_COLONS.sub(r":\1", ROLE.sub(_role, html))


def on_page_content(html: str, **_: Any) -> str:
    return clean(html)
