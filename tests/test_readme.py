"""The README's examples run as written (from the repository root)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from drake_push.scenario import scenario_from_dict

from .conftest import ROOT

BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_example_runs(index, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), {})


def test_readme_gives_the_two_set_up_commands():
    text = (ROOT / "README.md").read_text()
    first = (
        "pip install -e . && drake-push run scenarios/l_shape_free_a.yaml "
        "--html run.html --json run.json"
    )
    assert first in text
    assert 'pip install -e ".[test]" && python -m pytest -q' in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install" in ci and '-e ".[test]"' in ci and "pytest -q" in ci


def test_readme_command_outputs_are_ignored_by_git():
    ignored = (ROOT / ".gitignore").read_text().split()
    for output in ("/run.html", "/run.json", "/plan.png", "/plan.json", "/slide.html", "/runs/"):
        assert output in ignored


def test_readme_simulation_keys_are_a_valid_scenario_with_the_defaults():
    # The README's block of optional simulation keys, added to a built-in
    # scenario, loads, and the values it shows are the defaults.
    (block,) = re.findall(r"```yaml\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    base = yaml.safe_load((ROOT / "scenarios" / "l_shape_free_a.yaml").read_text())
    defaults = scenario_from_dict(base)
    stated = scenario_from_dict({**base, **yaml.safe_load(block)})
    assert stated.physics == defaults.physics
    assert stated.pusher == defaults.pusher
    assert stated.run == defaults.run
    assert stated.noise.position == defaults.noise.position
    assert stated.noise.angle == defaults.noise.angle
    assert stated.noise.direction == pytest.approx(defaults.noise.direction, abs=1e-4)


def test_readme_names_every_field_of_the_run_json():
    from dataclasses import fields

    from drake_push.sim.episode import EpisodeResult

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Simulating") : text.index("## Built-in scenarios")]
    missing = [f.name for f in fields(EpisodeResult) if f"`{f.name}`" not in section]
    assert not missing, f"README's drake-push run section does not describe {missing}"


def layout_names() -> set[Path]:
    """The paths the README's layout table names: a name with a ``/`` is
    from the repository's root, a bare one is in the folder of its row's
    first path."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## What is here") : text.index("## Planning")]
    named = set()
    for row in section.splitlines():
        if not row.startswith("| `"):
            continue
        names = re.findall(r"`([^`]+)`", row.split("|")[1])
        folder = Path(names[0]).parent
        for name in names:
            named.add(Path(name.rstrip("/")) if "/" in name else folder / name)
    return named


def test_the_layout_table_matches_the_tree():
    named = layout_names()
    missing = sorted(str(p) for p in named if not (ROOT / p).exists())
    assert not missing, f"the README's layout table names what is not there: {missing}"
    modules = {p.relative_to(ROOT) for p in (ROOT / "drake_push").rglob("*.py")}
    unnamed = sorted(str(m) for m in modules if m.name != "__init__.py" and m not in named)
    assert not unnamed, f"the README's layout table does not name {unnamed}"
    assert Path("drake_push/sim/episode_monitor.py") in named  # the test reads the table


def test_readme_l_task_figures_are_a_real_runs(tmp_path, capsys):
    """The first command's summary line under "What you should see", and
    the run section's sentence on the L task, against a real run of it
    (its printed line and its JSON; the wall time aside)."""
    import json

    from drake_push.cli import main

    out = tmp_path / "run.json"
    assert main(["run", "l_shape_free_a", "--json", str(out), "--quiet"]) == 0
    record = json.loads(out.read_text())
    printed = capsys.readouterr().out.splitlines()[0]
    text = (ROOT / "README.md").read_text()
    block = text[text.index("## What you should see") : text.index("## A short tour")]
    (stated,) = [line for line in block.splitlines() if line.startswith("l_shape_free_a: ")]

    def no_wall(line: str) -> str:
        return re.sub(r" simulated in \d+\.\d s,", " simulated in W s,", line)

    assert no_wall(stated) == no_wall(printed)
    sentence = (
        f"The L-shape task with the default learned controller and seed 0 takes "
        f"{record['pushes']} pushes, {record['sim_time_s']:.1f} s simulated "
        f"({record['skipped_time_s']:.1f} s more of the pusher's moves placed, not simulated)"
    )
    assert sentence in " ".join(text.split())


def test_readme_opens_the_notebooks_with_the_notebooks_extra():
    text = (ROOT / "README.md").read_text()
    assert 'pip install -e ".[notebooks]" && jupyter lab notebooks/' in text
    # pyproject.toml's notebooks extra brings JupyterLab (tomllib is 3.11's).
    pyproject = (ROOT / "pyproject.toml").read_text()
    (extra,) = re.findall(r"^notebooks = \[(.*?)^\]", pyproject, re.S | re.M)
    requirements = re.findall(r'^\s*"([^"]+)"', extra, re.M)
    assert any(re.match(r"jupyterlab\b", r) for r in requirements), requirements
