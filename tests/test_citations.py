"""Every section a comment cites is a heading in this repository's ``specs/``.

The rule (also in ``specs/README.md``): a bare section sign, wherever it is
written (code, tests, README, scripts, and ``specs/`` itself), means a section
of ``specs/reference.md``; any other document is named right before it,
``specs/capture.md §4`` outside ``specs/`` or ``capture.md §4`` anywhere. A
list or range after a name stays in that document (``capture.md §4, §9``,
``§2.1-§2.3``). ``§6.2 #3`` also needs item 3 in the numbered list of that
section. Nothing may name a document outside the repository.

``python tests/test_citations.py`` prints how many citations were checked.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"

#: What is scanned: every text file under these, and these files.
TREES = ("src", "tests", "bench", "fuzz", "scripts", "specs", "proto", "docs", ".ci")
FILES = ("README.md", "pyproject.toml")
#: Suffixes read as text; files without a suffix (``fuzz/run``, ``.ci/run``) too.
TEXT_SUFFIXES = {".py", ".pyi", ".md", ".toml", ".proto", ".json", ".txt", ".cfg", ".sh", ""}
SKIP_DIRS = {"__pycache__", ".hypothesis", ".mypy_cache", ".pytest_cache", ".ruff_cache", "mutants"}

SIGN = "\N{SECTION SIGN}"

#: A citation: an optional document name (possibly in backticks), the sign, a
#: section number, and optional list items ``#3``, ``#6–#8``, ``#1, #5``.
CITE = re.compile(
    r"(?:(?P<doc>(?:specs/)?[A-Za-z0-9_-]+\.md)`{0,2}\s+)?"
    + SIGN
    + r"(?P<sec>\d+(?:\.\d+)*)"
    + r"(?P<items>(?:\s?#\d+(?:\s?(?:,|–|-|/|and)\s?#\d+)*)?)"
)
#: What may stand between two citations of one list: ``, `` ``/`` ``-`` ``and`` …
CHAIN = re.compile(r"\s*(?:,|;|/|-|–|and|or|to)?\s*")
ITEM = re.compile(r"#(\d+)|(–|-)")

#: Documents outside the repository, named in any way. Built from parts so that
#: this file does not name them itself.
FORBIDDEN = (
    "bio-payload" + "-protocol",
    "shared" + "/reference",
    "../" + "shared",
    "STYLE" + ".md",
)
#: The dependency notes, outside ``specs/``, are spelled ``specs/libraries.md`` in full.
BARE_LIBRARIES = re.compile(r"(?<!specs/)(?<![\w/.-])libraries\.md")

HEADING = re.compile(r"^#{1,6}[ \t]+(\d+(?:\.\d+)*)\.?(?=[ \t]|$)", re.M)
LIST_ITEM = re.compile(r"^[ \t]{0,3}(\d+)\.[ \t]", re.M)
ANY_HEADING = re.compile(r"^#{1,6}[ \t]", re.M)


@dataclass(frozen=True)
class Citation:
    path: Path
    line: int
    text: str
    doc: str  # the specs file it resolves to, e.g. "reference.md"
    section: str
    items: tuple[int, ...]


def sections(text: str) -> dict[str, set[int]]:
    """Numbered headings of one markdown text, each with its list-item numbers."""
    starts = [m.start() for m in ANY_HEADING.finditer(text)] + [len(text)]
    out: dict[str, set[int]] = {}
    for m in HEADING.finditer(text):
        end = next(s for s in starts if s > m.start())
        body = text[m.end() : end]
        out[m.group(1)] = {int(i) for i in LIST_ITEM.findall(body)}
    return out


def spec_index() -> dict[str, dict[str, set[int]]]:
    return {p.name: sections(p.read_text(encoding="utf-8")) for p in sorted(SPECS.glob("*.md"))}


def scanned_files() -> Iterator[Path]:
    for name in FILES:
        if (ROOT / name).is_file():
            yield ROOT / name
    for tree in TREES:
        for dirpath, dirnames, filenames in os.walk(ROOT / tree):
            dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
            for f in sorted(filenames):
                if Path(f).suffix in TEXT_SUFFIXES:
                    yield Path(dirpath) / f


def _items(raw: str) -> tuple[int, ...]:
    """``#6–#8`` is 6, 7, 8; ``#1, #5`` is 1, 5."""
    out: list[int] = []
    ranged = False
    for m in ITEM.finditer(raw):
        if m.group(2):
            ranged = True
        elif ranged and out:
            out.extend(range(out[-1] + 1, int(m.group(1)) + 1))
            ranged = False
        else:
            out.append(int(m.group(1)))
    return tuple(out)


def citations(path: Path, text: str) -> Iterator[Citation | str]:
    """The citations of one file, or a problem (a string) for a bad document name."""
    doc: str | None = None
    last_end = -1
    for m in CITE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        named = m.group("doc")
        if named:
            name = named.removeprefix("specs/")
            if not (SPECS / name).is_file():
                yield f"{_rel(path)}:{line}: {m.group(0)!r} names {named}, not a file of specs/"
                doc, last_end = None, m.end()
                continue
            doc = name
        elif not (doc and last_end >= 0 and CHAIN.fullmatch(text[last_end : m.start()])):
            doc = "reference.md"
        last_end = m.end()
        items = _items(m.group("items"))
        yield Citation(path, line, m.group(0).strip(), doc, m.group("sec"), items)


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def problems(
    files: list[tuple[Path, str]], index: dict[str, dict[str, set[int]]]
) -> tuple[list[str], list[Citation]]:
    """Every unresolved citation and every outside document named, and all citations."""
    bad: list[str] = []
    found: list[Citation] = []
    for path, text in files:
        in_specs = path.is_relative_to(SPECS)
        for n, line in enumerate(text.splitlines(), 1):
            for word in FORBIDDEN:
                if word in line:
                    bad.append(f"{_rel(path)}:{n}: names {word!r}, outside the repository")
            if not in_specs and BARE_LIBRARIES.search(line):
                bad.append(f"{_rel(path)}:{n}: a bare libraries notes name: write specs/…")
        for c in citations(path, text):
            if isinstance(c, str):
                bad.append(c)
                continue
            found.append(c)
            heads = index.get(c.doc, {})
            where = f"{_rel(c.path)}:{c.line}: {c.text!r}"
            if c.section not in heads:
                bad.append(f"{where}: no heading {c.section} in specs/{c.doc}")
                continue
            missing = [i for i in c.items if i not in heads[c.section]]
            if missing:
                bad.append(f"{where}: no item {missing} in specs/{c.doc} {SIGN}{c.section}")
    return bad, found


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None  # binary (an image, a capture): no prose to check


def repo_files() -> list[tuple[Path, str]]:
    return [(p, t) for p in scanned_files() if (t := _read(p)) is not None]


# --------------------------------------------------------------------------- tests


def test_every_citation_resolves_and_nothing_outside_is_named() -> None:
    bad, found = problems(repo_files(), spec_index())
    assert not bad, f"{len(bad)} unresolved citations or outside documents:\n" + "\n".join(bad)
    assert len(found) > 500  # the scan really sees the code's citations


def test_the_checker_catches_each_kind_of_mistake() -> None:
    # The sign is spliced in so that this file holds none of these mistakes itself.
    s = SIGN
    text = "\n".join(
        [
            f"fine {s}4.11 and {s}6.2 #3, and {s}2.1-{s}2.3, `specs/capture.md` {s}4, {s}9",
            f"a section that is not there {s}4.99",
            f"an item past the list {s}6.2 #99",
            f"a range partly past it {s}9.1 #9–#12",
            f"a list carried into the wrong file capture.md {s}4, {s}4.11",
            f"a document that is not in specs/ notes.md {s}1",
            "the old name " + FORBIDDEN[0] + ".md",
            "and libraries" + ".md alone",
        ]
    )
    bad, found = problems([(ROOT / "src" / "planted.py", text)], spec_index())
    lines = sorted(int(b.split(":")[1]) for b in bad)
    assert lines == [2, 3, 4, 5, 6, 7, 8], bad
    fine = [c for c in found if c.line == 1]
    assert [(c.doc, c.section, c.items) for c in fine] == [
        ("reference.md", "4.11", ()),
        ("reference.md", "6.2", (3,)),
        ("reference.md", "2.1", ()),
        ("reference.md", "2.3", ()),
        ("capture.md", "4", ()),
        ("capture.md", "9", ()),
    ]


def test_items_and_sections_are_read_as_written() -> None:
    assert _items(" #6–#8") == (6, 7, 8)
    assert _items(" #1, #5") == (1, 5)
    heads = sections("## 8. What\n\n### 9.1 Exactly\n\n1. a\n2. b\n\n## 10. Bus\n")
    assert heads == {"8": set(), "9.1": {1, 2}, "10": set()}


if __name__ == "__main__":
    bad, found = problems(repo_files(), spec_index())
    distinct = {(c.doc, c.section) for c in found}
    print(f"{len(found)} citations, {len(distinct)} distinct sections, {len(bad)} problems")
    for b in bad:
        print(b)
