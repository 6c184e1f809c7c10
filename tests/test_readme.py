"""The README's examples run as written (from the repository root)."""

from __future__ import annotations

import re

import pytest

from .conftest import ROOT

BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_example_runs(index, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), {})


def test_readme_gives_the_two_set_up_commands():
    text = (ROOT / "README.md").read_text()
    assert "pip install -e . && drake-push plan scenarios/l_shape_free_a.yaml" in text
    assert 'pip install -e ".[test]" && python -m pytest -q' in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install" in ci and '-e ".[test]"' in ci and "pytest -q" in ci
