"""The ```python blocks of the docs pages run as written (each page in its own namespace)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = ["index.md", "risk.md"]
BLOCK = re.compile(r"```python\n(.*?)```", re.DOTALL)


@pytest.mark.parametrize("page", PAGES)
def test_page_snippets_run(page):
    text = (DOCS / page).read_text()
    blocks = BLOCK.findall(text)
    assert blocks, f"docs/{page} has no python snippet"
    namespace: dict = {"__name__": f"docs_{page}"}
    for code in blocks:
        exec(compile(code, f"docs/{page}", "exec"), namespace)
