"""Every reference the code makes to the project's documents resolves inside the repository
(issue 15: sixteen modules cited a SPEC.md that was not in the repository)."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONVENTIONS = REPO / "docs" / "conventions.md"


def _texts():
    files = [*sorted((REPO / "src" / "bvm").rglob("*.py")), *sorted((REPO / "tests").glob("*.py")),
             *sorted((REPO / "docs").glob("*.md")), *sorted((REPO / "benchmarks").glob("*.py")), REPO / "README.md"]
    return {p: p.read_text(encoding="utf-8") for p in files if p.name != "test_docs.py"}


def test_no_reference_to_a_spec_outside_the_repository():
    stale = [f"{p.relative_to(REPO)}:{t.count(n)}" for p, t in _texts().items()
             for n in ("SPEC.md", "SPEC section", "the SPEC") if n in t]
    assert not stale, f"cite docs/conventions.md section N instead: {stale}"


def test_every_conventions_reference_names_an_existing_section():
    sections = {int(n) for n in re.findall(r"^## (\d+)\. ", CONVENTIONS.read_text(encoding="utf-8"), flags=re.M)}
    assert sections == set(range(1, 10))
    refs = [(p, int(n)) for p, t in _texts().items()
            for n in re.findall(r"conventions\.md,? sections? (\d+)", t)]
    assert len(refs) >= 16
    bad = [f"{p.relative_to(REPO)}: section {n}" for p, n in refs if n not in sections]
    assert not bad


def test_every_docs_path_mentioned_exists():
    missing = sorted({f"{p.relative_to(REPO)} -> {m}" for p, t in _texts().items()
                      for m in re.findall(r"\bdocs/[\w.-]+\.md\b", t) if not (REPO / m).is_file()})
    assert not missing
