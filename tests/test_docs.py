"""The documentation cannot rot: the README's tutorial runs, the MkDocs site builds with
`--strict` (every page in the nav, every link and anchor, every `::: module` of the API
reference), and the pages cite only the repository's own files, as current figures."""
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").rglob("*.md"))


def tutorial_code() -> str:
    """The first ```python block under the README's "## Tutorial" heading."""
    text = README.read_text()
    section = text.split("\n## Tutorial\n", 1)
    assert len(section) == 2, "the README has no '## Tutorial' section"
    section = section[1].split("\n## ", 1)[0]
    block = re.search(r"^```python\n(.*?)^```", section, re.S | re.M)
    assert block, "the README's Tutorial section has no ```python block"
    return block[1]


def test_the_readme_tutorial_runs(tmp_path):
    code = tutorial_code()
    assert "load_gait" in code and "rollout" in code and "optimize(" in code
    (tmp_path / "tutorial.py").write_text(code)
    done = subprocess.run([sys.executable, "tutorial.py"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)      # a fresh machine compiles the kernels first
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    assert (tmp_path / "fwalk.h5").is_file() and (tmp_path / "first.h5").is_file()


@pytest.mark.skipif(not all(importlib.util.find_spec(m) for m in ("mkdocs", "material", "mkdocstrings_handlers")),
                    reason="the docs extra is not installed (pip install -e '.[docs]')")
def test_the_site_builds_strictly(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    assert (tmp_path / "site" / "api" / "simkit" / "index.html").is_file()


# what a page must not say: paths outside the repository, and lab-notebook history
OUTSIDE = [r"\.\./shared", r"shared/reference", r"\bSPEC\b", r"physics notes", r"\bissue \d+",
           r"\bthis session\b", r"\bUTC\b(?! time>)", r"\bcommit [0-9a-f]{7,40}\b"]


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_cite_only_the_repository(path):
    text = path.read_text()
    for pattern in OUTSIDE:
        hit = re.search(pattern, text)
        assert not hit, f"{path.name}: {hit[0]!r} ({text[max(0, hit.start() - 60):hit.end() + 60]!r})"


def test_readme_links_resolve():
    """Relative links and images of the README point at files of the repository."""
    text = README.read_text()
    targets = re.findall(r"\]\((?!https?:|#)([^)#\s]+)", text)
    assert targets
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, missing
