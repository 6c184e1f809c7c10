"""The documentation lives in the repository: nothing points outside it, and
every link of the README and ``docs/`` leads to a file that is there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.quick

#: The text a user reads or a tool loads (the recorded evaluation's files
#: under docs/evaluation are data, but they are text too and checked alike).
TEXT_SUFFIXES = {".py", ".md", ".toml", ".ipynb", ".yaml", ".cfg", ".txt"}
SKIPPED = {".git", "__pycache__", "build", ".pytest_cache", ".ruff_cache", "scenarios"}


def text_files() -> list[Path]:
    found = []
    for path in ROOT.rglob("*"):
        parts = path.relative_to(ROOT).parts
        if any(p in SKIPPED or p.endswith(".egg-info") for p in parts):
            continue
        if path.suffix in TEXT_SUFFIXES and path.is_file():
            found.append(path)
    return found


def test_nothing_points_outside_the_repository():
    shared = "shared"  # spelt apart, or this line would match itself
    outside = re.compile(rf"\.\./{shared}|/work/{shared}|\.\./\.\./")
    pointing = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in text_files()
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
        if outside.search(line)
    ]
    assert not pointing, f"these lines point outside the repository: {pointing}"


@pytest.mark.parametrize(
    "page", ["README.md", "docs/scenario-format.md", "docs/drake-notes.md", "docs/benchmarks.md"]
)
def test_every_link_of_a_page_leads_to_a_file(page):
    path = ROOT / page
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text())
    local = [link for link in links if not re.match(r"[a-z]+:", link)]
    missing = [link for link in local if not (path.parent / link).exists()]
    assert not missing, f"{page} links to what is not there: {missing}"


def test_the_scenario_format_page_names_every_top_level_key():
    from drake_push.scenario import _TOP_KEYS

    text = (ROOT / "docs" / "scenario-format.md").read_text()
    unnamed = [key for key in _TOP_KEYS if f"`{key}`" not in text and f"{key}:" not in text]
    assert not unnamed, f"docs/scenario-format.md does not describe {unnamed}"
