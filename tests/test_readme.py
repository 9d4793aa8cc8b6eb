"""The README's code runs as written, its test line is the one CI runs, and the studies index
lists every study."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
MARKER = "<!-- readme-test -->"
BLOCKS = re.findall(re.escape(MARKER) + r"\s*```python\n(.*?)```", README, flags=re.S)


def _section(block: str) -> str:
    before = README[: README.index(block)]
    return re.findall(r"^## (.+)$", before, flags=re.M)[-1]


def test_the_marked_blocks_are_the_quickstart_own_problem_and_own_method():
    assert README.count(MARKER) == len(BLOCKS) == 3
    assert [_section(b) for b in BLOCKS] == ["Quickstart", "Your own problem", "Your own method"]


@pytest.mark.parametrize("index", range(3), ids=["quickstart", "own-problem", "own-method"])
def test_readme_block_runs(index, capsys):
    namespace: dict = {"__name__": f"readme_block_{index}"}
    # dont_inherit: the block runs without this file's `from __future__ import annotations`
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec", dont_inherit=True), namespace)
    res = namespace["res"]
    assert np.all(np.isfinite(np.asarray(res.decision)))
    assert np.isfinite(float(res.margin))
    assert bool(res.feasible) == bool(float(res.margin) >= 0 and np.isfinite(float(res.cost)))
    assert capsys.readouterr().out.strip(), "the block prints its results"


def test_readme_test_line_is_the_ci_line():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    fenced = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
    test_lines = [line for block in fenced for line in block.splitlines() if "pytest" in line]
    assert len(test_lines) == 1
    assert test_lines[0] in ci


def test_readme_is_short_and_has_no_dates_or_issue_numbers():
    assert len(README.splitlines()) <= 260
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", README)
    assert not re.search(r"\b[Ii]ssue \d+", README)
    assert "shared/" not in README


def test_readme_links_to_existing_pages():
    """Every relative link resolves."""
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if target.startswith("http"):
            continue
        assert (ROOT / target).exists(), target


def test_readme_robot_block_is_the_example_script():
    """The "Your own robot" block is examples/your_own_robot.py, which tests/test_robots.py runs."""
    section = README[README.index("## Your own robot") : README.index("## Your own method")]
    block = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(block) == 1
    assert len([line for line in block[0].splitlines() if line.strip()]) <= 30
    script = (ROOT / "examples" / "your_own_robot.py").read_text()
    code = script.split('"""', 2)[2].strip() if script.startswith('"""') else script.strip()
    assert block[0].strip() == code


def test_every_study_is_in_the_studies_index():
    index = (ROOT / "studies" / "README.md").read_text()
    missing = [p.name for p in sorted((ROOT / "studies").glob("*.py")) if f"studies/{p.name}" not in index]
    assert not missing, f"add these studies to studies/README.md: {missing}"
