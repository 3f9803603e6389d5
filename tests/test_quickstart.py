"""The quick start reads as working: the embedded default experiment prints what the README says
it prints, its best and median improve over its generations, and most of its rollouts walk."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from optimize.commands.optimize_cmd import progress_line
from optimize.experiment import load_experiment
from optimize.run import optimize

ROOT = Path(__file__).resolve().parents[1]
PACE = re.compile(r"  [0-9.]+ rollouts/s  ETA [0-9:]+$")     # the machine's, not the run's


def quoted_output(path: Path) -> list[str]:
    """The ```text block of the Quick start section: what `musclegait optimize` prints."""
    text = path.read_text().split("## Quick start", 1)[1]
    return text.split("```text\n", 1)[1].split("```", 1)[0].splitlines()


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    reports = []
    out = tmp_path_factory.mktemp("quickstart") / "quickstart.h5"
    summary = optimize(load_experiment(None), out, backend="serial", progress=reports.append)
    return reports, summary


@pytest.mark.timeout(600)
@pytest.mark.parametrize("page", ["README.md", "docs/index.md"])
def test_the_quick_start_prints_what_the_readme_says(quickstart, page):
    reports, summary = quickstart
    quoted = quoted_output(ROOT / page)
    lines = [PACE.sub("", progress_line(r)) for r in reports]
    assert [PACE.sub("", line) for line in quoted[:len(lines)]] == lines
    assert f"best fitness {summary.best_fitness:.6g} (" in quoted[len(lines)]
    assert quoted[len(lines) + 1] == "failures: " + ", ".join(
        f"{k} {v}" for k, v in sorted(summary.failures.items()))


@pytest.mark.timeout(600)
def test_the_best_and_the_median_improve_and_most_rollouts_walk(quickstart):
    reports, summary = quickstart
    first, last = reports[0], reports[-1]
    assert len(reports) == 8
    assert last.best < first.best and last.median < first.median
    assert max(r.median for r in reports[-3:]) < min(r.median for r in reports[:3])
    failed = sum(summary.failures.values())
    assert failed < summary.evaluations / 2
    assert all(r.median is not None and r.best is not None for r in reports)
