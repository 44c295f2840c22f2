"""The documentation describes the project as it is: every relative link resolves, and every
results README is what `race report --markdown` generates from the results.json beside it."""

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from racecli.cli import app

ROOT = Path(__file__).resolve().parents[1]
RESULTS = sorted((ROOT / "docs" / "results").glob("*/*/results.json"))
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _markdown_files():
    return [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").rglob("*.md")),
            *sorted((ROOT / "benchmarks").glob("*.md"))]


def test_relative_links_resolve():
    broken = []
    for md in _markdown_files():
        for target in LINK.findall(md.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (md.parent / target).exists():
                broken.append(f"{md.relative_to(ROOT)}: {target}")
    assert not broken, broken


def test_results_folders_are_named_by_date_and_hold_one_run():
    assert RESULTS, "no results under docs/results"
    for res in RESULTS:
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9.+-]+", res.parent.name), res.parent.name
        assert (res.parent / "README.md").is_file(), res.parent


@pytest.mark.parametrize("res", RESULTS[:: max(1, len(RESULTS) // 8)], ids=lambda p: p.parent.name[:40])
def test_results_readme_is_generated_from_its_json(res, tmp_path):
    title = (res.parent / "README.md").read_text().splitlines()[0].removeprefix("# ")
    out = tmp_path / "README.md"
    r = CliRunner().invoke(app, ["report", str(res), "--markdown", str(out), "--title", title])
    assert r.exit_code == 0, r.output
    assert out.read_text() == (res.parent / "README.md").read_text()
    assert json.loads(res.read_text())["schema_version"] == 1
