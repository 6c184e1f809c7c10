"""Shared fixtures: the project's scenarios and small random generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drake_push.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_FILES = sorted((ROOT / "scenarios").glob("*.yaml"))
#: Scenarios with no collision-free path (by construction).
INFEASIBLE = {"no_path"}


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def pytest_addoption(parser):
    parser.addoption(
        "--slow", action="store_true", default=False, help="also run the tests marked slow"
    )


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: long (minutes; e.g. the CLI fuzzer), skipped unless --slow is given"
    )


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="slow: give --slow to run it")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def scenario_ids(files=SCENARIO_FILES):
    return [f.stem for f in files]


@pytest.fixture(params=SCENARIO_FILES, ids=scenario_ids())
def any_scenario(request):
    return load_scenario(request.param)


@pytest.fixture(autouse=True, scope="session")
def private_rule_cache(tmp_path_factory):
    """No test reads or writes the user's rule cache (``drake-push run
    --controller context`` uses it by default): one private folder for the
    session, unless a test points ``DRAKE_PUSH_CACHE_DIR`` elsewhere."""
    import os

    folder = tmp_path_factory.mktemp("rule_cache")
    saved = os.environ.get("DRAKE_PUSH_CACHE_DIR")
    os.environ["DRAKE_PUSH_CACHE_DIR"] = str(folder)
    yield folder
    if saved is None:
        os.environ.pop("DRAKE_PUSH_CACHE_DIR", None)
    else:
        os.environ["DRAKE_PUSH_CACHE_DIR"] = saved
