"""The documentation holds together: every relative link in the Markdown files resolves (a file that
exists, and a ``#anchor`` that is a heading of it, GitHub-style), the README stays an introduction that
shows the two commands, every setting is named in docs/configuration.md, and no tracked file cites a
design document outside the repository (docs/architecture.md is the design document).
"""

from __future__ import annotations

import importlib
import re
import subprocess
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
README_MAX_LINES = 300
# The design document that used to be cited but never was in the repository; spelled in two pieces so that
# this file does not mention it.
OUTSIDE_DOC = "DESIGN" + ".md"

FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")
# [text](target) or [text](target "title"); images too. Autolinks <http://...> are not relative.
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def markdown_files() -> list[Path]:
    """README.md, docs/*.md and every other tracked Markdown file."""
    found = {README, *sorted((ROOT / "docs").glob("*.md"))}
    found |= {p for p in tracked_files() if p.suffix == ".md"}
    return sorted(p for p in found if p.is_file())


def tracked_files() -> list[Path]:
    """The repository's tracked files (``git ls-files``); without git, every file outside build folders."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=30)
        return [ROOT / name for name in out.stdout.decode().split("\0") if name]
    except (OSError, subprocess.SubprocessError):
        skip = {".git", ".venv", "run", "artifacts", "reports", ".cache", "node_modules", "__pycache__"}
        return [p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts)]


def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks."""
    out, fenced = [], False
    for no, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((no, line))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text without Markdown, lower-cased, punctuation dropped (letters,
    digits, spaces, hyphens and underscores kept), spaces to hyphens."""
    text = INLINE_CODE.sub(lambda m: m.group(2), heading)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)       # [text](link) -> text
    text = re.sub(r"[*_]{1,3}(\S(?:.*?\S)?)[*_]{1,3}", r"\1", text)  # emphasis
    out = []
    for ch in text.strip().lower():
        if ch in " -_" or ch.isalnum() or unicodedata.category(ch).startswith("M"):
            out.append("-" if ch == " " else ch)
    return "".join(out)


def anchors(path: Path) -> set[str]:
    """Every heading's anchor in ``path``, with GitHub's -1, -2 ... suffixes for repeated headings."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose_lines(path.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(path: Path) -> list[str]:
    """The relative links of ``path`` that lead nowhere, as 'file:line: target (why)'."""
    bad = []
    for no, line in prose_lines(path.read_text(encoding="utf-8")):
        line = INLINE_CODE.sub("", line)
        for target in LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):     # http:, https:, mailto:, ...
                continue
            file_part, _, anchor = target.partition("#")
            dest = path if not file_part else (path.parent / file_part).resolve()
            where = f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:{no}: {target}"
            if not dest.exists():
                bad.append(f"{where} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{where} (no heading with anchor #{anchor} in {dest.name})")
    return bad


def test_every_relative_link_resolves() -> None:
    files = markdown_files()
    assert README in files and len(files) > 5
    bad = [b for f in files for b in broken_links(f)]
    assert bad == [], "broken links:\n" + "\n".join(bad)


def test_the_check_catches_a_broken_file_and_a_broken_anchor(tmp_path: Path) -> None:
    (tmp_path / "other.md").write_text("# Other doc\n\n## The `bench` commands: one, two\n")
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\n## Running it\n\n"
                   "[ok](other.md) [ok](other.md#the-bench-commands-one-two) [ok](#running-it) "
                   "[ok](https://example.org/x.md) `[code](nowhere.md)`\n"
                   "[gone](missing.md) [bad anchor](other.md#nope) [bad here](#title-2)\n\n"
                   "```\n[in a block](also-missing.md)\n# not a heading\n```\n")
    bad = broken_links(doc)
    assert [b.split(": ", 1)[1] for b in bad] == [
        "missing.md (no such file)",
        "other.md#nope (no heading with anchor #nope in other.md)",
        "#title-2 (no heading with anchor #title-2 in doc.md)",
    ]


@pytest.mark.parametrize("heading, anchor", [
    ("Results: the paper's Tables 3 and 4 on the realistic profile",
     "results-the-papers-tables-3-and-4-on-the-realistic-profile"),
    ("Running `bench all`", "running-bench-all"),
    ("Measured (2-core machine, shared with other work; 160x120 px frames)",
     "measured-2-core-machine-shared-with-other-work-160x120-px-frames"),
    ("Sensor realism of the embedded simulator (`clean` and `realistic` profiles)",
     "sensor-realism-of-the-embedded-simulator-clean-and-realistic-profiles"),
    ("2026-12-18: `make test-compose`", "2026-12-18-make-test-compose"),
])
def test_slugs_follow_github(heading: str, anchor: str) -> None:
    assert slug(heading) == anchor


def test_readme_is_an_introduction_with_the_two_commands() -> None:
    text = README.read_text(encoding="utf-8")
    lines = text.count("\n") + (not text.endswith("\n"))
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES}): move detail to docs/"
    for command in ("make run", "make test"):
        assert re.search(rf"^{command}\b", text, re.M), f"README.md does not show `{command}` as a command line"


def test_every_docs_file_is_reachable_from_the_readme() -> None:
    linked = {(README.parent / t.partition("#")[0]).resolve()
              for _, line in prose_lines(README.read_text(encoding="utf-8")) for t in LINK.findall(line)}
    missing = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "docs").glob("*.md")) if p.resolve() not in linked]
    assert missing == [], f"docs not in the README's index: {missing}"


def test_no_file_cites_a_design_document_outside_the_repository() -> None:
    offenders = []
    for path in tracked_files():
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue                                      # binary files (episode sets, images)
        offenders += [f"{path.relative_to(ROOT)}:{no}" for no, line in enumerate(text.splitlines(), 1)
                      if OUTSIDE_DOC in line]
    assert offenders == [], f"{OUTSIDE_DOC} is not in the repository (docs/architecture.md is): {offenders}"


def _env_names() -> dict[str, list[str]]:
    """Every settings field of every service, the bus and the router, as the variables that set it."""
    from pydantic import AliasChoices

    classes = {f"services.{s}.settings": importlib.import_module(f"services.{s}.settings").Settings
               for s in ("planner", "sim", "llm_parser", "perception", "mapping")}
    classes["services.common.bus"] = importlib.import_module("services.common.bus").BusSettings
    classes["contextnav.router"] = importlib.import_module("contextnav.router").RouterSettings
    out: dict[str, list[str]] = {}
    for where, cls in classes.items():
        prefix = cls.model_config.get("env_prefix", "")
        for name, field in cls.model_fields.items():
            alias = field.validation_alias
            if isinstance(alias, AliasChoices):
                names = [c.upper() for c in alias.choices if isinstance(c, str) and c.upper().startswith("CNAV_")]
            elif isinstance(alias, str):
                names = [alias.upper()]
            else:
                names = [f"{prefix}{name}".upper()]
            out[f"{where}.{name}"] = names
    return out


def test_configuration_names_every_setting() -> None:
    text = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    shared = {"http_host", "http_port", "max_body_bytes"}       # one row: CNAV_<SERVICE>_HTTP_HOST / ...
    missing = [f"{field} ({' or '.join(names)})" for field, names in _env_names().items()
               if field.rsplit(".", 1)[1] not in shared and not any(n in text for n in names)]
    assert missing == [], f"settings docs/configuration.md does not name: {missing}"
