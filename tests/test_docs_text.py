"""The project's text speaks of the project as it is, and its references resolve.

Scanned: README.md, every page under docs/, the docstrings and comments of rafnn_cli/ and tests/,
and the comments of the TOML files in data/, pipelines/ and tests/ (CHANGELOG.md and
benchmarks/README.md hold the history and are left out). A test fails on

* a temporary-folder path (``/tmp/…``, a ``mktemp`` name);
* words about how the work was organised: numbered work rounds, who worked in parallel, the
  machine's load while measuring, issue numbers, commit hashes, nicknames;
* a reference to a heading that does not exist: a Markdown link ``page.md#anchor`` (anchors as
  MkDocs makes them: Python-Markdown's ``toc`` extension) or a citation such as
  ``docs/metrics.md, "The CI gate"`` or ``README, "Install"`` (a heading that starts so).
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
import tomllib
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import markdown
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_NOTES = ROOT.parent / "shared" / "paper"
"""Where the paper and its reading notes (NOTES.md) live: beside the checkout, not in it."""
THIS_FILE = Path(__file__).resolve()

_ORDINALS = r"(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|\d+(?:st|nd|rd|th))"
FORBIDDEN = {
    "a temporary-folder path": r"(?<![\w.])/tmp\b|\btmp\.[A-Za-z0-9]{6,}\b|\bmktemp\b",
    "a numbered work round": rf"\b{_ORDINALS}\s+(?:work\s+)?(?:session|round)s?\b|\bsessions?[\s-]+\d+\b",
    "a work session": r"\b(?:this|that|previous|next|earlier|later|last)\s+session\b|\bin\s+one\s+session\b",
    "who did the work": r"\bhelpers?\s+(?:working|worked|ran|running|in\s+parallel|session)\b"
    r"|\b(?:other|parallel|several|\d+|two|three|four|five|six|seven|eight|nine)\s+helpers\b"
    r"|\b(?:the|another|a|one)\s+helper\s+(?:working|who|that\s+worked)\b|\bhelper\s+[a-z]+\)",
    "the machine's load": r"\bunder\s+load\b|\bload\s+average\b",
    "an issue number": r"\bissue\s+#?\d+\b|#\d+\s+items?\b|\(#\d+\)",
    "a nickname": r"\b(?:anasurv|simsurv|batchsurv|mutsurv)\b|\bthe\s+lead\b",
}
HEX = re.compile(r"(?<![\w-])(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}(?![\w-])")
"""A commit hash: 7 to 40 hex digits with at least one digit and one letter."""
HASH_CONTEXT = re.compile(r"(?:--hash\s+|hash16\b.{0,20}|sha256\b.{0,20})$", re.IGNORECASE)
"""Text just before a hex run that makes it a configuration or content hash, not a commit."""

MD_LINK = re.compile(r"\[[^\]]*\]\((?P<target>[^)\s]+)\)")
CITATION = re.compile(
    r"(?P<file>(?:[\w.-]+/)*[\w.-]+\.md|\bREADME\b)(?:'s)?(?:,|\s+section|\s+under|:)?\s*"
    r"[\"“](?P<heading>[^\"”]{3,100}?)[\"”]"
)
PATH_ANCHOR = re.compile(r"(?<![\w/(.-])(?P<file>(?:[\w.-]+/)*[\w.-]+\.md)#(?P<anchor>[\w-]+)")


# --------------------------------------------------------------------------- the text


def markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def python_files() -> list[Path]:
    files = sorted((ROOT / "rafnn_cli").rglob("*.py")) + sorted((ROOT / "tests").rglob("*.py"))
    return [path for path in files if path.resolve() != THIS_FILE]


def python_prose(source: str) -> Iterator[tuple[int, str]]:
    """(line, text) of every comment and docstring of a Python source."""
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        # the docstring, and a string statement after an assignment (it documents the name)
        for index, statement in enumerate(node.body):
            documents = index == 0 or isinstance(node.body[index - 1], ast.Assign | ast.AnnAssign)
            value = statement.value if isinstance(statement, ast.Expr) else None
            if documents and isinstance(value, ast.Constant) and isinstance(value.value, str):
                yield statement.lineno, value.value


def toml_files() -> list[Path]:
    return [path for folder in ("data", "pipelines", "tests") for path in sorted((ROOT / folder).rglob("*.toml"))]


def toml_comments(text: str) -> Iterator[tuple[int, str]]:
    """(line, text) of every comment of a TOML file (from a ``#`` outside a string to the line's end)."""
    for number, line in enumerate(text.splitlines(), 1):
        quoted = False
        for index, character in enumerate(line):
            if character == '"':
                quoted = not quoted
            elif character == "#" and not quoted:
                yield number, line[index + 1 :]
                break


def prose(path: Path) -> list[tuple[int, str]]:
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".py":
        return list(python_prose(text))
    if path.suffix == ".toml":
        return list(toml_comments(text))
    return [(number, line) for number, line in enumerate(text.splitlines(), 1)]


def forbidden_words(text: str) -> list[str]:
    """What in ``text`` speaks of how the work was organised or of a temporary folder."""
    found = [
        f"{reason}: {match.group(0)!r}"
        for reason, pattern in FORBIDDEN.items()
        for match in re.finditer(pattern, text, re.IGNORECASE)
    ]
    for match in HEX.finditer(text):
        before = text[max(0, match.start() - 40) : match.start()]
        after = text[match.end() : match.end() + 6]
        if HASH_CONTEXT.search(before) or after.startswith((".mcap", "-1.mc")):
            continue
        found.append(f"a commit hash: {match.group(0)!r}")
    return found


# --------------------------------------------------------------------------- headings and anchors


@cache
def headings(path: Path) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(heading texts, anchors) of a Markdown file, the anchors as MkDocs makes them."""
    renderer = markdown.Markdown(extensions=["toc", "attr_list", "tables", "admonition"])
    renderer.convert(path.read_text(encoding="utf-8"))
    texts: list[str] = []
    anchors: list[str] = []

    def walk(tokens: list[dict]) -> None:
        for token in tokens:
            texts.append(re.sub(r"<[^>]+>", "", token["name"]))
            anchors.append(token["id"])
            walk(token["children"])

    walk(renderer.toc_tokens)  # type: ignore[attr-defined]
    return tuple(texts), tuple(anchors)


def _normal(text: str) -> str:
    return re.sub(r"[`*_]", "", text).strip().lower()


def resolve(name: str, source: Path) -> Path | None:
    """The Markdown file a reference names, from the file that holds it."""
    if name == "README":
        return ROOT / "README.md"
    candidates = [source.parent / name, ROOT / name, ROOT / "docs" / name, PAPER_NOTES / name]
    return next((path.resolve() for path in candidates if path.is_file()), None)


def dead_references(text: str, source: Path) -> list[str]:
    """Every reference in ``text`` (from ``source``) to a Markdown file or heading that does not exist."""
    dead = []
    for match in MD_LINK.finditer(text):
        target = match["target"]
        if re.match(r"[a-z]+:", target):
            continue
        name, _, anchor = target.partition("#")
        if name and not name.endswith(".md"):
            continue
        path = resolve(name, source) if name else source
        if path is None:
            dead.append(f"link to a missing page: {target}")
        elif anchor and anchor not in headings(path)[1]:
            dead.append(f"link to a missing heading: {target}")
    for match in PATH_ANCHOR.finditer(text):
        path = resolve(match["file"], source)
        if path is None:
            dead.append(f"reference to a missing page: {match.group(0)}")
        elif match["anchor"] not in headings(path)[1]:
            dead.append(f"reference to a missing heading: {match.group(0)}")
    for match in CITATION.finditer(text):
        if match["file"] == "NOTES.md" and not PAPER_NOTES.is_dir():
            continue  # a checkout without the paper's folder beside it cannot check these
        path = resolve(match["file"], source)
        wanted = _normal(" ".join(match["heading"].split()))
        if path is None:
            dead.append(f"citation of a missing page: {match.group(0)}")
        elif not any(_normal(heading).startswith(wanted) for heading in headings(path)[0]):
            dead.append(f"citation of a missing heading: {match.group(0)}")
    return dead


# --------------------------------------------------------------------------- the checks


def _relative(path: Path) -> str:
    return str(path.relative_to(ROOT))


SCANNED = markdown_files() + python_files() + toml_files()


@pytest.mark.parametrize("path", SCANNED, ids=_relative)
def test_text_speaks_of_the_project_as_it_is(path: Path) -> None:
    problems = [f"{_relative(path)}:{line}: {word}" for line, text in prose(path) for word in forbidden_words(text)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("path", SCANNED, ids=_relative)
def test_every_heading_reference_resolves(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    if path.suffix in (".py", ".toml"):
        text = "\n".join(chunk for _, chunk in prose(path))
    problems = [f"{_relative(path)}: {reference}" for reference in dead_references(text, path)]
    assert not problems, "\n".join(problems)


def test_the_readme_says_why_of_every_declared_dependency() -> None:
    """Each package of pyproject.toml (dependencies and every optional group) is named in bold in
    the README's "Why these libraries"."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = list(project["dependencies"])
    for group in project["optional-dependencies"].values():
        declared += group
    names = {re.split(r"[\[<>=!~ ;]", requirement, maxsplit=1)[0].lower() for requirement in declared}
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Why these libraries") :]
    section = section[: section.index("\n## ", 1)]
    explained = {name.lower().split("[")[0] for name in re.findall(r"\*\*([\w.\[\]-]+)\*\*", section)}
    assert not names - explained, f"README.md, Why these libraries: not explained: {sorted(names - explained)}"


# The checker itself, on text made to fail it.


@pytest.mark.parametrize(
    "text",
    [
        "Measured in the fifth session on a quiet machine.",
        "numbers from session 6",
        "measured under load (load average 8)",
        "three helpers worked in parallel",
        "the reader fix (issue #12)",
        "main at c27f097 was slower",
        "written to /tmp/r by the test",
        "kept in /tmp/mut6/fast",
        "anasurv's survivors",
    ],
)
def test_forbidden_words_are_found(text: str) -> None:
    assert forbidden_words(text)


@pytest.mark.parametrize(
    "text",
    [
        "A pytest fixture with scope session.",
        "ControllerSession.rate evaluates the law.",
        "`rafnn runs --prune --hash 3f2a9c01 --yes`",
        "runs/payload/rafnn/0f17e6e102ee18cf.mcap",
        "the test helpers in tests/cli_helpers.py",
        "1e-10 and 2.5e-3 are numbers, deadbeef is a word",
    ],
)
def test_ordinary_words_pass(text: str) -> None:
    assert not forbidden_words(text)


def test_dead_references_are_found(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("# Page\n\n## The CI gate\n\nText.\n", encoding="utf-8")
    assert not dead_references('[gate](page.md#the-ci-gate), page.md, "The CI gate"', page)
    assert dead_references("[gate](page.md#no-such-heading)", page)
    assert dead_references('see page.md, "No such heading"', page)
    assert dead_references("[gone](missing.md)", page)
    assert dead_references('README, "No such section here"', page)


def test_anchors_are_mkdocs_anchors(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("# A page\n\n## Reading a log another tool wrote (JSON or a ROS 2 bag)\n", encoding="utf-8")
    assert headings(page)[1] == ("a-page", "reading-a-log-another-tool-wrote-json-or-a-ros-2-bag")
