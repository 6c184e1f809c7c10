"""Controller and neighbourhood names, each defined once (drake_push.registry)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push import registry
from drake_push.control import context, factory
from drake_push.registry import (
    CONTEXT_CONTROLLER,
    CONTROLLER_NAMES,
    FREE_SPACE_CONTROLLERS,
    NEIGHBOURHOOD_NAMES,
    NEIGHBOURHOODS,
    check_controller,
)

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes


def test_the_controller_names_are_the_free_space_ones_and_context():
    assert FREE_SPACE_CONTROLLERS == ("handcoded", "geometric", "learned")
    assert CONTROLLER_NAMES == (*FREE_SPACE_CONTROLLERS, CONTEXT_CONTROLLER)
    assert CONTEXT_CONTROLLER == "context"
    # The factory's names are these very values.
    assert factory.CONTROLLER_NAMES is CONTROLLER_NAMES
    assert factory.FREE_SPACE_CONTROLLERS is FREE_SPACE_CONTROLLERS


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_check_controller_accepts_every_known_name(name):
    assert check_controller(name) == name


def test_check_controller_names_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown controller 'fancy'; known: handcoded, "
                       r"geometric, learned, context$"):  # fmt: skip
        check_controller("fancy")
    with pytest.raises(ValueError, match=r"known: handcoded, geometric, learned$"):
        check_controller(CONTEXT_CONTROLLER, FREE_SPACE_CONTROLLERS)


def test_make_controller_refuses_the_context_name_with_the_same_message():
    from drake_push.shapes import shape

    with pytest.raises(ValueError, match=r"unknown controller 'context'; known: handcoded, "):
        factory.make_controller("context", shape("L"))


def test_the_neighbourhood_names_are_the_offsets_keys():
    assert NEIGHBOURHOOD_NAMES == ("orthogonal", "full", "deep")
    assert NEIGHBOURHOOD_NAMES == tuple(NEIGHBOURHOODS)
    assert context.NEIGHBOURHOODS is NEIGHBOURHOODS
    assert context.ORTHOGONAL_NEIGHBOURS is registry.ORTHOGONAL_NEIGHBOURS


@pytest.mark.parametrize("name,count", [("orthogonal", 6), ("full", 26), ("deep", 12)])
def test_each_neighbourhood_is_distinct_nonzero_integer_offsets(name, count):
    offsets = NEIGHBOURHOODS[name]
    assert offsets.shape == (count, 3) and offsets.dtype == np.int64
    assert len({tuple(o) for o in offsets}) == count
    assert not (offsets == 0).all(axis=1).any()
