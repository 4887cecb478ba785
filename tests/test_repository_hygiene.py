"""Product files speak of the product alone: no work periods, people, issue numbers or lent machines, and no
reference to files outside the repository (the physics is cited from docs/physics.md, the paper by its title).

The scan covers every tracked text file (``git ls-files``; the working tree when git is not available) except the
test data, committed benchmark outputs and this file.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

TEXT_SUFFIXES = {".py", ".md", ".toml", ".mk", ".in", ".sh", ".cfg", ".txt", ".yml", ".yaml", ".html"}
TEXT_NAMES = {"Makefile", "run", ".gitignore"}
SKIP_DIRS = {".git", ".venv", "build", ".numba_cache", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}
SKIP_PREFIXES = ("tests/data/", "benchmarks/out/", "out/")
SELF = "tests/test_repository_hygiene.py"

#: (what it catches, pattern); case-insensitive except where a pattern says (?-i:...)
PATTERNS = [
    ("a work period", r"(?<!test )(?<!scope=\")\bsessions?\b"),  # pytest's session scope is not one
    ("an issue number", r"\bissues?\s*(?:no\.?\s*)?#?\s*\d+"),
    ("an issue number", r"(?<![\w/#&])#\d{1,5}\b"),
    ("a person", r"\bengineers?\b"),
    ("a person", r"\bthe lead\b|\blead engineer\b"),
    ("a person", r"\bhelper (?:session|engineer|agent)s?\b"),
    ("a lent machine", r"\b(?:was|were|is|not) lent\b|\bnot drawn\b|\bGPU machine\b"),
    ("a diary", r"\bI (?:ran|checked|measured|found|chose|tried|could|did)\b"),
    ("a file outside the repository", r"\.\./shared\b|\bshared/(?:PHYSICS|STYLE|research|peers|paper|hooks)\b"),
    ("a file outside the repository", r"(?-i:\bPHYSICS\.md\b|\bREPORT\.md\b)|\bresearch/[\w.-]+\.md\b"),
    ("a file outside the repository", r"\b(?:geometry|dem-physics|dem-validation-cases|adhesion|style-anchors)\.md\b"),
    ("a file outside the repository", r"000_fb58c28e78d9a363|/work/"),
]
COMPILED = [(what, re.compile(p, re.IGNORECASE)) for what, p in PATTERNS]


def product_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        names = [n for n in out.splitlines() if n]
    except (OSError, subprocess.CalledProcessError):
        names = [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*")
                 if p.is_file() and not SKIP_DIRS & set(p.relative_to(ROOT).parts)]
    keep = []
    for n in names:
        p = Path(n)
        if n == SELF or n.startswith(SKIP_PREFIXES) or any(part.endswith(".egg-info") for part in p.parts):
            continue
        if p.suffix in TEXT_SUFFIXES or p.name in TEXT_NAMES:
            keep.append(n)
    return sorted(keep)


def hits(text: str) -> list[tuple[int, str, str]]:
    """(line number, what, the matched text) of every pattern found in ``text``."""
    found = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for what, rx in COMPILED:
            m = rx.search(line)
            if m:
                found.append((lineno, what, m.group(0)))
    return found


@pytest.mark.parametrize("text", [
    "measured in the sixth session", "see issue 10", "fixed in issue #7", "as in #12", "engineer P's benchmark",
    "asked of the lead", "this task was not lent a GPU machine", "I checked the frames",
    "cite ../shared/PHYSICS.md", "research/dem-physics.md §4.1", "paper/000_fb58c28e78d9a363.txt",
    "/work/shared/peers/meshes/cone.stl", "REPORT.md §3", "geometry.md §3",
])
def test_every_pattern_is_caught(text):
    assert hits(text), text


@pytest.mark.parametrize("text", [
    "docs/physics.md §3.2", "tests.helpers import invoke", "numba/numba#10556", "a Design-Expert run",
    "`make -j16` on a 16-core node", "leads to a smaller step", "the radius is drawn uniformly",
    "the shared cache of the machine",
])
def test_product_language_passes(text):
    assert not hits(text), hits(text)


def test_product_files_speak_of_the_product_only():
    files = product_files()
    assert len(files) > 50 and "README.md" in files and "docs/physics.md" in files
    bad = []
    for name in files:
        try:
            text = (ROOT / name).read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError):
            continue
        bad += [f"{name}:{ln}: {what} ({match!r})" for ln, what, match in hits(text)]
    assert not bad, "product files that speak of their making or cite files outside the repository:\n" + \
        "\n".join(bad)
