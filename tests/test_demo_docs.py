"""The demo writes only under results/; README's table is the demo's, between markers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firl_torchrl.recipes import demo
from firl_torchrl.recipes.compare import COLUMNS

ROOT = Path(__file__).resolve().parents[1]
#: a table cell: ``mean ± std`` over seeds (with "(k of n seeds)" when NaN seeds are left out),
#: or ``pooled [low, high]`` (a 95% interval)
CELL = re.compile(r"^-?\d+\.\d+ (± \d+\.\d+( \(\d+ of \d+ seeds\))?|\[-?\d+\.\d+, -?\d+\.\d+\])$")


def _table(text: str) -> list[list[str]]:
    """The Markdown table rows between the demo-table markers (exactly one block)."""
    assert text.count(demo.TABLE_START) == 1 and text.count(demo.TABLE_END) == 1
    block = text.split(demo.TABLE_START, 1)[1].split(demo.TABLE_END, 1)[0]
    rows = [ln for ln in block.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in rows]


def test_readme_table_parses_and_has_every_demo_method():
    rows = _table((ROOT / "README.md").read_text(encoding="utf-8"))
    head, rule, body = rows[0], rows[1], rows[2:]
    metrics = [label for label, _ in COLUMNS]
    assert head == ["method", *metrics, "reaches the goal", "slip-region paths"]
    assert all(set(c) <= set("-: ") for c in rule) and len(rule) == len(head)
    assert [r[0] for r in body] == list(demo.METHODS)
    n = len(demo.SEEDS)
    for r in body:
        assert len(r) == len(head) and all(CELL.match(c) for c in r[1 : 1 + len(metrics)]), r
        assert re.fullmatch(rf"\d of {n} seeds", r[-2]), r
        assert re.fullmatch(rf"\d+ of {100 * n}", r[-1]), r


def _fake_demo_output(out: Path, methods=demo.METHODS) -> None:
    out.mkdir(parents=True)
    lines = ["**DirectionalTerrain** (mean ± std over seeds 0, 1, 2)", ""]
    lines.append("| method | " + " | ".join(label for label, _ in COLUMNS) + " |")
    lines.append("|" + " --- |" * (len(COLUMNS) + 1))
    lines += [f"| {m} | " + " | ".join(["0.500 ± 0.100"] * len(COLUMNS)) + " |" for m in methods]
    (out / "comparison.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    for name in demo.FIGURES:
        (out / name).write_bytes(b"png " + name.encode())


def test_demo_writes_only_under_its_output_folder(tmp_path, monkeypatch):
    """Run from a checkout, the demo used to copy its figures over docs/img/demo_*.png."""
    (tmp_path / "src" / "firl_torchrl").mkdir(parents=True)
    (tmp_path / "docs" / "img").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)

    from firl_torchrl import cli

    def fake_compare(args, imports=()):
        out = Path(next(a for a in args if a.startswith("out=")).split("=", 1)[1])
        _fake_demo_output(out)
        return 0

    monkeypatch.setattr(cli, "cmd_compare", fake_compare)
    assert cli.main(["demo"]) == 0  # what make demo runs
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert written and all(p.startswith("results/demo/") for p in written), written


def test_publish_copies_the_table_between_the_markers_and_the_figures(tmp_path):
    page = "intro\n\n" + demo.TABLE_START + "\nold table\n" + demo.TABLE_END + "\n\nrest\n"
    (tmp_path / "README.md").write_text(page, encoding="utf-8")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "other.md").write_text("no markers here\n", encoding="utf-8")
    _fake_demo_output(tmp_path / "results" / "demo")
    written = demo.publish(tmp_path / "results" / "demo", root=tmp_path)
    text = (tmp_path / "README.md").read_text(encoding="utf-8")
    assert text.startswith("intro\n\n") and text.endswith("\n\nrest\n") and "old table" not in text
    assert [r[0] for r in _table(text)[2:]] == list(demo.METHODS)
    assert (tmp_path / "docs" / "other.md").read_text() == "no markers here\n"
    for name in demo.FIGURES:
        assert (tmp_path / "docs" / "img" / f"demo_{name}").read_bytes() == b"png " + name.encode()
    assert tmp_path / "README.md" in written
    # publishing twice changes nothing
    demo.publish(tmp_path / "results" / "demo", root=tmp_path)
    assert (tmp_path / "README.md").read_text(encoding="utf-8") == text


def test_publish_without_a_demo_run_says_run_make_demo(tmp_path):
    with pytest.raises(FileNotFoundError, match="run `make demo` first"):
        demo.publish(tmp_path / "results" / "demo", root=tmp_path)


def test_firl_demo_is_the_compare_the_docs_describe(monkeypatch):
    """``firl demo`` (``make demo``) runs ``firl compare`` with the demo's recipe, the user's
    arguments last; ``python -m firl_torchrl.recipes.demo`` points to it."""
    import subprocess
    import sys

    from firl_torchrl import cli

    seen = []
    monkeypatch.setattr(cli, "cmd_compare", lambda args, imports=(): seen.append(args) or 0)
    assert cli.main(["demo", "seeds=[0]"]) == 0
    assert seen == [demo.compare_args(["seeds=[0]"])]
    assert seen[0] == [
        "task=DirectionalTerrain",
        f"methods=[{','.join(demo.METHODS)}]",
        "seeds=[0,1,2,3,4]",
        f"episodes={demo.EPISODES}",
        "jobs=2",
        *demo.PRESET,
        "seeds=[0]",  # the user's arguments win
        f"out={demo.OUT}",
    ]
    make = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert "\t$(BIN)/firl demo\n" in make and "\t$(BIN)/firl demo publish\n" in make
    old = subprocess.run(
        [sys.executable, "-m", "firl_torchrl.recipes.demo"], capture_output=True, text=True
    )
    assert old.returncode == 2 and "firl demo" in old.stderr
