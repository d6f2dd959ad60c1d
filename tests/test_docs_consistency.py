"""The docs agree with the code and with each other, and read as a front page and user docs.

- every relative link of README.md and docs/ (notes included) resolves, anchors too;
- README.md is a front page: at most 120 lines, the two commands, how to activate the venv,
  the CPU wheel index, a link into docs/index.md, and every ``firl`` command line it shows is
  one the command accepts (checked without training);
- the numbers the docs state about the recipes are the recipes' (quantiles, sweep seeds, the
  goal radius of the seeds' terrain);
- user docs carry no issue numbers and cite no file outside the repository; dated lab notes
  live in docs/notes/.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: pages a benchmark script writes (their text lives in benchmarks/*.py) or owned elsewhere
GENERATED = {
    "contour_exact.md",
    "contour_continuous.md",
    "terrain_exact.md",
    "risk_measurements.md",
}
USER_PAGES = sorted(
    [ROOT / "README.md"]
    + [p for p in DOCS.glob("*.md") if p.name not in GENERATED and not p.name.startswith("bench_")]
)
ALL_PAGES = sorted([ROOT / "README.md", *DOCS.rglob("*.md")])
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.DOTALL)
    return {_slug(m) for m in re.findall(r"^#+ (.*)$", text, flags=re.MULTILINE)}


@pytest.mark.parametrize("page", ALL_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.DOTALL)
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+://", target) or target.startswith("mailto:"):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.relative_to(ROOT)}: broken link {target!r}"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{page.relative_to(ROOT)}: no anchor {target!r}"


def _readme() -> str:
    return (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_is_a_front_page():
    text = _readme()
    assert len(text.splitlines()) <= 120
    for needle in (
        "make demo",
        "make test",
        "source .venv/bin/activate",
        "--index-url https://download.pytorch.org/whl/cpu",
        "(docs/index.md)",
        "## Quickstart",
        "<!-- demo-table:start -->",
    ):
        assert needle in text, needle
    assert not re.search(r"\bissue \d+", text, flags=re.IGNORECASE)


def test_the_risk_guide_is_a_guide_and_links_its_measurements():
    """docs/risk.md says what each learner does and which keys to set (about 300 lines); the
    tables of seeds and timings live on docs/risk_measurements.md, which it links."""
    guide = (DOCS / "risk.md").read_text(encoding="utf-8")
    assert len(guide.splitlines()) <= 310
    assert "(risk_measurements.md" in guide
    assert "### Its keys, and when to change them" in guide
    assert "risk.md" in (DOCS / "risk_measurements.md").read_text(encoding="utf-8")


def _firl_lines(text: str) -> list[list[str]]:
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL)
    lines = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#", 1)[0].strip()
            if line.startswith("firl "):
                lines.append(shlex.split(re.sub(r"<[^>]*>", "PLACEHOLDER", line))[1:])
    return lines


@pytest.mark.parametrize("page", [ROOT / "README.md", DOCS / "cli.md"], ids=lambda p: p.name)
def test_the_firl_lines_the_docs_show_are_accepted(page, monkeypatch, tmp_path):
    """Each ``firl ...`` line is parsed and its recipe composed (no training, nothing written)."""
    from firl_torchrl import cli

    monkeypatch.chdir(tmp_path)
    lines = _firl_lines(page.read_text(encoding="utf-8"))
    assert lines
    for args in lines:
        args = [a for a in args if "PLACEHOLDER" not in a.partition("=")[0]]  # a bare <...>
        name, rest = args[0], args[1:]
        if name.startswith("-") or any(a in ("-h", "--help") for a in rest):
            continue
        if name in ("compare", "sweep-slope"):
            a, overrides = cli._compare_args(name, rest)
            from firl_torchrl.recipes import compose

            for m in a["methods"]:
                compose([f"method={m}", f"task={a['task']}", *overrides])
        elif name == "train":
            mine, _, overrides = cli._split(rest, ["resume"], "train")
            if "resume" not in mine:
                from firl_torchrl.recipes import compose

                compose(overrides)
        elif name == "evaluate":
            mine, raw, extra = cli._split(rest, list(cli.COMMANDS["evaluate"].keys), name)
            assert not extra, extra
            cli.parse_deterministic(mine.get("deterministic", True), raw.get("deterministic"))
        else:
            assert name in cli.COMMANDS, name
    assert list(tmp_path.iterdir()) == []


def test_stated_recipe_numbers_are_the_recipes():
    conf = ROOT / "src" / "firl_torchrl" / "recipes" / "conf"
    k = {
        m: OmegaConf.load(conf / "method" / f"{m}.yaml").num_quantiles
        for m in ("firl_nested", "dist_ppo")
    }
    recipes_md = (DOCS / "recipes.md").read_text(encoding="utf-8")
    said = re.search(r"set `num_quantiles: (\d+)`", recipes_md)
    assert said and {int(said.group(1))} == set(k.values()), (said, k)
    # the slope sweep: the seeds its command ran and the seeds docs/index.md says
    robustness = (DOCS / "robustness.md").read_text(encoding="utf-8")
    seeds = re.search(r"seeds=\[([\d,]+)\]", robustness).group(1).split(",")
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    assert f"x {len(seeds)} seeds" in index


def test_the_goal_radius_said_is_the_layouts():
    from firl_torchrl.envs import seeds_terrain
    from firl_torchrl.exact.terrain_lattice import TerrainLayout

    radius = TerrainLayout().goal_radius
    said = re.findall(r"goal radius (\d+(?:\.\d+)?) m", seeds_terrain.__doc__)
    assert said and all(float(r) == radius for r in said), (said, radius)
    tasks = (DOCS / "tasks.md").read_text(encoding="utf-8")
    assert f"goal radius {radius} m" in tasks


@pytest.mark.parametrize("page", USER_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_user_docs_have_no_issue_numbers_and_cite_only_the_repository(page):
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"\bissues? \d+", text, flags=re.IGNORECASE), page.name
    assert "DESIGN.md" not in text and "design card" not in text, page.name


def test_the_seeds_terrain_is_defined_where_the_docs_point():
    tasks = (DOCS / "tasks.md").read_text(encoding="utf-8")
    assert "## The seeds' terrain" in tasks
    section = tasks.split("## The seeds' terrain", 1)[1].split("\n## ", 1)[0]
    for needle in ("uphill", "high-slip peak", "Blind Ascent", "tacking"):
        assert needle in section, needle
    assert "tasks.md#the-seeds-terrain" in _readme()


def test_lab_notes_are_dated_and_listed():
    notes = sorted(p.name for p in (DOCS / "notes").glob("*.md") if p.name != "README.md")
    assert notes and all(re.match(r"\d{4}-\d{2}-\d{2}_[\w-]+\.md$", n) for n in notes), notes
    listed = (DOCS / "notes" / "README.md").read_text(encoding="utf-8")
    assert all(f"({n})" in listed for n in notes)
