"""The documentation site builds without a warning, and what it shows a new user runs."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    p = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    site = tmp_path / "site"
    api = (site / "reference" / "api" / "simulation" / "index.html").read_text()
    assert 'id="jaxslip.simulation.integrate.simulate"' in api  # rendered from docstrings
    assert ":class:" not in api
    config = (site / "reference" / "config" / "index.html").read_text()
    assert "experiment: single_wheel" in config and "normal_load" in config
    assert "jaxslip list" in (site / "reference" / "cli" / "index.html").read_text()


def _python_block(page: str, heading: str) -> str:
    text = (ROOT / "docs" / page).read_text()
    section = text.split(f"## {heading}\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_first_script_of_getting_started_runs(tmp_path):
    code = _python_block("getting-started.md", "A first script")
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr
    rows = [line.split() for line in p.stdout.splitlines()]
    assert [r[:2] for r in rows] == [["0.1", "True"], ["0.8", "True"]]
    assert float(rows[0][2]) > 0.5 > 0.1 > float(rows[1][2])  # spins on ice, rolls on grip


def test_the_readme_is_a_landing_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    quick = text.split("## Quick start", 1)[1].split("```", 2)[1]
    commands = [c for c in quick.splitlines()[1:] if c.strip()]
    assert len(commands) == 2 and "jaxslip run configs/" in commands[0]
    assert "pytest" in commands[1]
    assert "../shared" not in text  # the papers are cited, not pointed at outside the repo
