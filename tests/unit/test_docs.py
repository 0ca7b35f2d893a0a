"""The docs are self-contained: every "design §N" resolves to a heading of docs/design.md,
nothing points into the folder beside the repository, and the relative Markdown links of
README.md and docs/*.md reach files (and headings) that exist.

A clone must be able to follow every reference the code and docs make; these checks fail
on the first one that leads nowhere, naming the file and line.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DESIGN = ROOT / "docs" / "design.md"

#: Where "design §N" may be cited and the kinds of file read there.
CITING_DIRS = ("autopilot", "auv_common", "sitl", "auv_lab", "docs", "config")
CITING_SUFFIXES = (".py", ".md", ".yaml")
#: Everything in the repository that could point outside it.
ALL_DIRS = (*CITING_DIRS, "tests", "bench", "systemd", ".ci")
TOP_FILES = ("README.md", "Makefile", "pyproject.toml")

OUTSIDE = "../" + "shared/"  # split so this file does not match itself
SECTION = r"\d+(?:\.\d+)?"
# "design §4", "design §3, §6, §8", "design §6.1 and §6.2", "design section 7"
DESIGN_REF = re.compile(
    rf"design\s+(?:§\s*|section\s+)({SECTION}(?:\s*(?:,|and|or|/)\s*§?\s*{SECTION})*)",
    re.IGNORECASE,
)
BARE_REF = re.compile(rf"§\s*({SECTION})")  # inside design.md itself: "(§8)"
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$")
NUMBERED = re.compile(rf"^({SECTION})\.?(?:\s|$)")
MD_LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)|!\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def _files(dirs: tuple[str, ...], suffixes: tuple[str, ...] | None) -> Iterator[Path]:
    for d in dirs:
        base = ROOT / d
        if not base.is_dir():
            continue
        for p in sorted(base.rglob("*")):
            wanted = suffixes is None or p.suffix in suffixes
            if wanted and p.is_file() and "__pycache__" not in p.parts:
                yield p


def citing_files() -> list[Path]:
    return [*_files(CITING_DIRS, CITING_SUFFIXES), ROOT / "README.md"]


def design_sections(text: str) -> set[str]:
    """Section numbers ("4", "6.1") that have a heading in design.md's text."""
    found = set()
    for line in _outside_fences(text):
        m = HEADING.match(line)
        if m:
            n = NUMBERED.match(m.group(1))
            if n:
                found.add(n.group(1))
    return found


def cited_sections(text: str, bare: bool = False) -> list[tuple[int, str]]:
    """(line number, section) of every "design §N" in ``text`` (every "§N" with ``bare``)."""
    out = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for m in DESIGN_REF.finditer(line):
            out += [(lineno, s) for s in re.findall(SECTION, m.group(1))]
        if bare:
            out += [(lineno, m.group(1)) for m in BARE_REF.finditer(line)]
    return out


def unresolved(text: str, sections: set[str], bare: bool = False) -> list[tuple[int, str]]:
    return [(n, s) for n, s in cited_sections(text, bare) if s not in sections]


def _outside_fences(text: str) -> Iterator[str]:
    fenced = False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            yield line


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to dashes."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    out: set[str] = set()
    for line in _outside_fences(path.read_text()):
        m = HEADING.match(line)
        if m:
            base = slug(m.group(1))
            name, k = base, 1
            while name in out:  # GitHub numbers repeated headings
                name, k = f"{base}-{k}", k + 1
            out.add(name)
    return out


def broken_links(path: Path, root: Path = ROOT) -> list[str]:
    """Relative links of a Markdown file whose target file (or heading) does not exist."""
    bad = []
    name = path.relative_to(root)
    for line in _outside_fences(path.read_text()):
        for m in MD_LINK.finditer(line):
            target = m.group(1) or m.group(2)
            if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("//"):
                continue  # http:, https:, mailto: ... are not files of this repository
            file_part, _, anchor = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path
            if not dest.exists():
                bad.append(f"{name}: link {target!r}: no file {file_part}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{name}: link {target!r}: no heading #{anchor}")
    return bad


def test_design_has_every_section_the_code_cites() -> None:
    sections = design_sections(DESIGN.read_text())
    # the numbering the citations use: 1-9, and 6.1-6.6 under section 6
    assert {str(n) for n in range(1, 10)} <= sections, sorted(sections)
    assert {f"6.{n}" for n in range(1, 7)} <= sections, sorted(sections)
    problems, total = [], 0
    for path in citing_files():
        text = path.read_text()
        bare = path == DESIGN
        total += len(cited_sections(text, bare))
        for lineno, sec in unresolved(text, sections, bare):
            problems.append(f"{path.relative_to(ROOT)}:{lineno}: design §{sec} has no heading")
    assert not problems, "\n".join(problems)
    assert total >= 30, f"only {total} references found: is the scan reading the files?"


def test_the_checker_flags_a_section_that_does_not_exist() -> None:
    sections = design_sections("# T\n## 1. A\n### 6.1 B\n```\n## 7. in a code block\n```\n")
    assert sections == {"1", "6.1"}
    text = "see design §1, §6.1 and §6.2\n(design §7)\nDesign section 9\n"
    assert unresolved(text, sections) == [(1, "6.2"), (2, "7"), (3, "9")]
    assert unresolved("as §8 says", sections, bare=True) == [(1, "8")]


def test_nothing_points_outside_the_repository() -> None:
    problems = []
    paths = [*_files(ALL_DIRS, None), *(ROOT / f for f in TOP_FILES)]
    for path in paths:
        if path.suffix in (".png", ".pyc") or not path.exists():
            continue
        for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if OUTSIDE in line:
                problems.append(f"{path.relative_to(ROOT)}:{lineno}: {line.strip()}")
    assert not problems, "\n".join(problems)


def test_relative_markdown_links_reach_existing_files_and_headings() -> None:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    problems = [p for page in pages for p in broken_links(page)]
    assert not problems, "\n".join(problems)


def test_no_reference_to_the_design_document_outside_the_repository() -> None:
    """A reference to a design document outside the repository reads "DESIGN" (a file
    beside it); ``SURF_DESIGN`` and a quoted ``mavlink="DESIGN"`` are parameter names."""
    external = re.compile(r'(?<![A-Z_"])DESIGN(?![A-Z_"])')
    problems = [
        f"{path.relative_to(ROOT)}:{lineno}: {line.strip()}"
        for path in citing_files()
        for lineno, line in enumerate(path.read_text().splitlines(), 1)
        if external.search(line)
    ]
    assert not problems, "\n".join(problems)
    assert external.search("see DESIGN section 4") and not external.search("SURF_DESIGN")
    assert not external.search('mavlink="DESIGN",')


def test_the_link_checker_flags_a_missing_file_and_a_missing_heading(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other\n## 2. Second part\n")
    page.write_text(
        "[ok](other.md#2-second-part) [gone](missing.md) [bad](other.md#third) "
        "[web](https://example.org/x.md)\n"
    )
    assert broken_links(page, root=tmp_path) == [
        "page.md: link 'missing.md': no file missing.md",
        "page.md: link 'other.md#third': no heading #third",
    ]


#: Line limits: the README is the front page (what it is, the two commands, the headline
#: tables, links), every page under docs/ a reference of one subject.
README_MAX_LINES = 300
DOC_MAX_LINES = 800


def oversized(pages: list[Path], limit: int, root: Path = ROOT) -> list[str]:
    """The pages longer than ``limit`` lines, each named with its length."""
    out = []
    for page in pages:
        n = len(page.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append(f"{page.relative_to(root)}: {n} lines (limit {limit})")
    return out


def test_the_readme_and_every_doc_stay_within_their_line_limits() -> None:
    docs = sorted((ROOT / "docs").glob("*.md"))
    assert len(docs) >= 10, "is the scan reading docs/?"
    problems = [
        *oversized([ROOT / "README.md"], README_MAX_LINES),
        *oversized(docs, DOC_MAX_LINES),
    ]
    assert not problems, "\n".join(problems)


def test_the_size_check_names_a_page_over_its_limit(tmp_path: Path) -> None:
    short, long = tmp_path / "short.md", tmp_path / "long.md"
    short.write_text("line\n" * 3)
    long.write_text("line\n" * 4)
    assert oversized([short, long], 3, root=tmp_path) == ["long.md: 4 lines (limit 3)"]


#: An issue named by its number (the word, an optional "#", digits), or a test module named
#: after one.
ISSUE_NUMBER = re.compile(r"\bissues?\s*#?\d+|test_" + r"issue\d", re.IGNORECASE)
#: Code, tests, configs and the reference docs (docs/history.md is where history goes).
NO_ISSUE_DIRS = ("autopilot", "auv_common", "sitl", "auv_lab", "tests", "bench", "config")


def issue_numbers(path: Path, root: Path = ROOT) -> list[str]:
    """Each line of ``path`` that names an issue by its number."""
    text = path.read_text(encoding="utf-8", errors="replace")
    return [
        f"{path.relative_to(root)}:{n}: {line.strip()}"
        for n, line in enumerate(text.splitlines(), 1)
        if ISSUE_NUMBER.search(line)
    ]


def test_code_tests_and_reference_docs_name_no_issue_numbers() -> None:
    paths = [
        *_files(NO_ISSUE_DIRS, (".py", ".yaml", ".md")),
        ROOT / "README.md",
        *(p for p in sorted((ROOT / "docs").glob("*.md")) if p.name != "history.md"),
    ]
    assert len(paths) > 100, "is the scan reading the tree?"
    problems = [p for path in paths for p in issue_numbers(path)]
    assert not problems, "\n".join(problems)


def test_the_issue_number_check_flags_a_number_and_not_a_word(tmp_path: Path) -> None:
    page = tmp_path / "page.py"
    word = "iss" + "ue"  # split, so that this file does not match itself
    page.write_text(f"# see {word} 12\n# an {word} of units\n# {word.title()}s #6 and 7\n")
    assert issue_numbers(page, root=tmp_path) == [
        f"page.py:1: # see {word} 12",
        f"page.py:3: # {word.title()}s #6 and 7",
    ]


#: A named section of a page: ``docs/X.md "Title"`` (one or more quoted titles, possibly
#: in parentheses, after a comma, across a comment's line break) or ``docs/X.md section 3a``
#: (``sections 3 and 5``, ``sections 3-4``). Markdown links are checked by their anchors.
PAGE_REF = re.compile(
    r"docs/(?P<page>[a-z0-9_-]+\.md)`?"
    r"(?:[\s#,(`]*(?P<titles>\"[^\"]+\"(?:[\s#,]+\"[^\"]+\")*)"
    r"|\s+sections?\s+(?P<numbers>\d+[a-z]?(?:\s*(?:,|and|or|-)\s*\d+[a-z]?)*))"
)
REF_SUFFIXES = (".py", ".md", ".yaml")
REF_DIRS = ("autopilot", "auv_common", "sitl", "auv_lab", "bench", "tests", "docs", "config")


def page_headings(path: Path) -> tuple[list[str], set[str]]:
    """A page's headings (the number dropped, lower case) and its section numbers."""
    titles, numbers = [], set()
    for line in _outside_fences(path.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if m:
            text = m.group(1)
            n = re.match(r"^(\d+[a-z]?(?:\.\d+)?)\.?\s+(.*)$", text)
            if n:
                numbers.add(n.group(1))
                text = n.group(2)
            titles.append(re.sub(r"\s+", " ", text.replace("`", "")).lower())
    return titles, numbers


def unresolved_page_refs(path: Path, docs: Path, root: Path = ROOT) -> list[str]:
    """Each ``docs/X.md "Title"`` / ``section N`` in ``path`` whose page has no such heading
    (a title matches the start of a heading, the heading's own number dropped)."""
    text = path.read_text(encoding="utf-8", errors="replace")
    bad = []
    for m in PAGE_REF.finditer(text):
        page = docs / m.group("page")
        where = f"{path.relative_to(root)}:{text.count(chr(10), 0, m.start()) + 1}"
        if not page.exists():
            bad.append(f"{where}: no page docs/{m.group('page')}")
            continue
        titles, numbers = page_headings(page)
        if m.group("titles"):
            for quoted in re.findall(r"\"([^\"]+)\"", m.group("titles")):
                want = re.sub(r"\s*\n\s*#?\s*", " ", quoted).replace("`", "").lower()
                if not any(t.startswith(want) for t in titles):
                    bad.append(f"{where}: docs/{m.group('page')} has no section {quoted!r}")
        else:
            ends = re.findall(r"\d+[a-z]?", m.group("numbers"))
            wanted = set(ends)
            span = "-" in m.group("numbers") and len(ends) == 2
            if span and ends[0].isdigit() and ends[1].isdigit():
                wanted = {str(k) for k in range(int(ends[0]), int(ends[1]) + 1)}
            bad += [
                f"{where}: docs/{m.group('page')} has no section {n}"
                for n in sorted(wanted - numbers)
            ]
    return bad


def test_named_sections_of_the_docs_exist() -> None:
    here = Path(__file__).resolve()  # its own examples name pages that do not exist
    paths = [p for p in (*_files(REF_DIRS, REF_SUFFIXES), ROOT / "README.md") if p != here]
    refs = sum(len(PAGE_REF.findall(p.read_text(errors="replace"))) for p in paths)
    assert refs >= 40, f"only {refs} references found: is the scan reading the files?"
    problems = [p for path in paths for p in unresolved_page_refs(path, ROOT / "docs")]
    assert not problems, "\n".join(problems)


def test_the_section_checker_flags_a_missing_title_and_number(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "a.md").write_text("# A\n## 2. Second part (`x.py`)\n## 3a. Third\n## Loss of it\n")
    code = tmp_path / "code.py"
    code.write_text(
        '# docs/a.md "Loss of it", docs/a.md section 2, docs/a.md ("Second\n'
        '# part") docs/a.md sections 2 and 3a\n'
        '# docs/a.md "Loss of power" docs/a.md section 4 docs/b.md "X" docs/a.md sections 1-2\n'
    )
    assert unresolved_page_refs(code, docs, root=tmp_path) == [
        "code.py:3: docs/a.md has no section 'Loss of power'",
        "code.py:3: docs/a.md has no section 4",
        "code.py:3: no page docs/b.md",
        "code.py:3: docs/a.md has no section 1",
    ]


#: A docstring says what a piece is and why, in at most this many lines; the detail (rules,
#: equations, tables, figures) is in the doc it names.
DOCSTRING_MAX_LINES = 15
DOCSTRING_DIRS = ("autopilot", "sitl", "auv_common")
#: Docstrings still over the limit, at their present length: they may shrink, not grow
#: (an entry whose docstring is now within the limit is harmless, and dropped when seen).
DOCSTRING_CEILINGS = {
    "autopilot/control/authority.py:<module>": 35,
}


def long_docstrings(path: Path, limit: int, root: Path = ROOT) -> dict[str, int]:
    """``{"file:name": lines}`` of each module, class or function docstring over ``limit``."""
    out = {}
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            n = len(doc.splitlines()) if doc else 0
            if n > limit:
                out[f"{path.relative_to(root)}:{getattr(node, 'name', '<module>')}"] = n
    return out


def test_docstrings_stay_short() -> None:
    paths = list(_files(DOCSTRING_DIRS, (".py",)))
    assert len(paths) > 80, "is the scan reading the packages?"
    found = {k: n for p in paths for k, n in long_docstrings(p, DOCSTRING_MAX_LINES).items()}
    problems = [
        f"{k}: docstring of {n} lines (limit {DOCSTRING_CEILINGS.get(k, DOCSTRING_MAX_LINES)})"
        for k, n in sorted(found.items())
        if n > DOCSTRING_CEILINGS.get(k, DOCSTRING_MAX_LINES)
    ]
    assert not problems, "\n".join(problems)


def test_the_docstring_check_names_a_long_one(tmp_path: Path) -> None:
    mod = tmp_path / "m.py"
    body = "\n".join(f"line {k}" for k in range(4))
    mod.write_text(
        f'"""Short."""\n\n\ndef f():\n    """{body}\n    """\n\n\nclass C:\n    """One."""\n'
    )
    assert long_docstrings(mod, 3, root=tmp_path) == {"m.py:f": 5}
    assert long_docstrings(mod, 5, root=tmp_path) == {}
