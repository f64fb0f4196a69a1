"""Run the README's "A short tour of the API" as written: ``python examples/readme_tour.py``.

The code blocks are read from README.md itself (so the tour and this script cannot drift apart)
and executed in order in one namespace, in a temporary folder (the tour saves ``map.h5``).
``tests/test_readme.py`` runs this in ``make test``.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
#: The section whose Python blocks are the tour.
TOUR_HEADING = "## A short tour of the API"


def tour_blocks(readme: Path = README) -> list[str]:
    """The ```python blocks of the tour section, in order."""
    text = readme.read_text(encoding="utf-8")
    start = text.index(TOUR_HEADING)
    end = text.find("\n## ", start + len(TOUR_HEADING))
    section = text[start:end if end >= 0 else len(text)]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def run_tour(readme: Path = README) -> dict[str, object]:
    """Execute the tour blocks in a temporary working folder; returns the namespace."""
    namespace: dict[str, object] = {"__name__": "__readme_tour__"}
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="bvm-tour-") as tmp:
        os.chdir(tmp)
        try:
            for i, block in enumerate(tour_blocks(readme)):
                exec(compile(block, f"{readme.name} tour block {i + 1}", "exec"), namespace)
        finally:
            os.chdir(cwd)
    return namespace


if __name__ == "__main__":
    ns = run_tour()
    print(f"README tour: {len(tour_blocks())} blocks ran; map {ns['m']!r}")
    sys.exit(0)
