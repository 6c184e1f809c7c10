"""The random streams, defined once (drake_push.streams)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.control.context import ContextKey
from drake_push.streams import Stream, stream_rng

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

#: The integers the recorded episodes were drawn with (second seed word).
HISTORICAL = {
    "SUPPORTS": 1,
    "SENSOR": 2,
    "PUSH_DIRECTION": 3,
    "CONTROLLER": 4,
    "SUPPORT_CHANGE": 5,
    "TRIAL_SUPPORTS": 6,
    "TRIAL_DIRECTION": 7,
    "ESTIMATOR": 8,
    "TIMESTEP_BENCH": 10,
}


def test_the_streams_keep_their_historical_integers():
    assert {s.name: int(s) for s in Stream} == HISTORICAL


def test_the_streams_are_unique():
    values = [int(s) for s in Stream]
    assert len(set(values)) == len(values)


@pytest.mark.parametrize("stream", list(Stream))
@pytest.mark.parametrize("words", [(), (0,), (3,), (12, 5)])
def test_stream_rng_draws_what_default_rng_drew(stream, words):
    seed = 17
    expected = np.random.default_rng([seed, int(stream), *words]).random(4)
    np.testing.assert_array_equal(stream_rng(seed, stream, *words).random(4), expected)


def test_different_streams_and_words_draw_different_numbers():
    draws = {(int(s), w): stream_rng(3, s, w).random() for s in Stream for w in (1, 2, 7)}
    assert len(set(draws.values())) == len(draws)


def test_the_context_stream_word_is_code_times_64_plus_sector():
    keys = [ContextKey("p", "full", code, sector) for code in (0, 1, 5, 63, 2**26 - 1)
            for sector in (0, 1, 7, 63)]  # fmt: skip
    assert [k.stream_word for k in keys] == [k.code * 64 + k.sector for k in keys]
    assert len({k.stream_word for k in keys}) == len(keys)
    assert ContextKey("p", "orthogonal", 0).stream_word == 0
