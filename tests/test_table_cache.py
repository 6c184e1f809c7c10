"""The learned controller's forward table kept in the user cache: read back
equal to the one built, keyed by what it depends on, rebuilt when damaged."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.control import factory
from drake_push.shapes import shape


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DRAKE_PUSH_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("DRAKE_PUSH_TABLE_CACHE", raising=False)
    factory.learned_table.cache_clear()
    yield tmp_path / "tables"
    factory.learned_table.cache_clear()


def test_a_cached_table_is_the_table_built(cache):
    square = shape("square")
    built = factory.learned_table(square, 0.3, 0.005, 0)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    factory.learned_table.cache_clear()
    read = factory.learned_table(square, 0.3, 0.005, 0)
    assert read is not built
    np.testing.assert_array_equal(read.samples, built.samples)
    np.testing.assert_array_equal(read.actions.points, built.actions.points)
    assert (read.mu_contact, read.pusher_radius) == (0.3, 0.005)
    assert not list(cache.glob(".*"))  # no temporary left behind


def test_the_key_follows_what_the_table_depends_on():
    square = shape("square")
    key = factory.table_key(square, 0.3, 0.005, 0)
    assert key == factory.table_key(shape("square"), 0.3, 0.005, 0)
    others = {
        factory.table_key(shape("L"), 0.3, 0.005, 0),
        factory.table_key(square, 0.25, 0.005, 0),
        factory.table_key(square, 0.3, 0.006, 0),
        factory.table_key(square, 0.3, 0.005, 1),
    }
    assert key not in others and len(others) == 4


def test_a_damaged_cached_table_is_built_again(cache):
    square = shape("square")
    built = factory.learned_table(square, 0.3, 0.005, 0)
    (path,) = cache.glob("*.npz")
    path.write_bytes(b"not a table")
    factory.learned_table.cache_clear()
    again = factory.learned_table(square, 0.3, 0.005, 0)
    np.testing.assert_array_equal(again.samples, built.samples)
    factory.learned_table.cache_clear()
    assert factory._read_table(path, again.actions) is not None  # replaced whole


def test_the_table_cache_can_be_turned_off(cache, monkeypatch):
    monkeypatch.setenv("DRAKE_PUSH_TABLE_CACHE", "0")
    factory.learned_table(shape("square"), 0.3, 0.005, 0)
    assert not cache.exists()
