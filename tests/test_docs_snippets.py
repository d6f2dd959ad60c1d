"""Every ```python block of README.md and docs/*.md runs as written (one namespace per page).

A block that needs long training may opt out with a first line
``# docs-test: skip (<reason>)``; it then shows up as a skipped test with that reason
(and a marker without a reason fails). No block opts out today.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted(
    str(p.relative_to(ROOT))
    for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    if "```python" in p.read_text(encoding="utf-8")
)
BLOCK = re.compile(r"```python\n(.*?)```", re.DOTALL)
SKIP = re.compile(r"#\s*docs-test:\s*skip\b\s*(.*)")


def _blocks(page: str) -> list[tuple[str, str | None]]:
    """``(code, skip reason or None)`` of each python block of ``page``."""
    out = []
    for code in BLOCK.findall((ROOT / page).read_text(encoding="utf-8")):
        first = code.lstrip().splitlines()[0] if code.strip() else ""
        m = SKIP.match(first)
        reason = m.group(1).strip(" ()") if m else None
        assert reason != "", f"{page}: a docs-test skip marker must give its reason"
        out.append((code, reason))
    return out


def test_every_page_with_python_is_collected():
    assert {"README.md", "docs/index.md", "docs/risk.md", "docs/tasks.md"} <= set(PAGES)


@pytest.fixture(autouse=True)
def _task_registry_restored():
    """A page may register tasks (docs/tasks.md "Adding a task"); later tests in this worker
    must see the built-in registry only (test_recipes checks every listed task has a recipe)."""
    from firl_torchrl.envs import registry

    saved = list(registry._FAMILIES)
    yield
    registry._FAMILIES[:] = saved


@pytest.mark.parametrize("page", PAGES)
def test_page_snippets_run(page):
    namespace: dict = {"__name__": f"docs_{Path(page).stem}"}
    skipped = []
    for i, (code, reason) in enumerate(_blocks(page)):
        if reason is not None:
            skipped.append(f"block {i + 1}: {reason}")
            continue
        exec(compile(code, page, "exec"), namespace)
    if page == "README.md":  # Hopper ends at a fall: rollout(100) gives [T, 1], T <= 100
        shape = tuple(namespace["td"]["next", "finsler_cost"].shape)
        assert len(shape) == 2 and shape[1] == 1 and 1 <= shape[0] <= 100, shape
        said = re.search(r'finsler_cost"\]\s*#\s*\[(\w+), 1\]', (ROOT / page).read_text())
        assert said, "README: the finsler_cost line lost its shape comment"
        if said.group(1).isdigit():  # a literal length must be the one a rollout gives
            assert int(said.group(1)) == shape[0], (said.group(0), shape)
        # the env feeds a float32 policy: DoubleToFloat is in the snippet (issue 28)
        td = namespace["td"]
        assert td["observation"].dtype == torch.float32, td["observation"].dtype
        assert "actor" in namespace and td["action"].dtype == torch.float32
    if skipped:
        pytest.skip(f"{page}: ran the other blocks; skipped {'; '.join(skipped)}")
