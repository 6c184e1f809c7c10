"""The episode's random streams, defined once.

Every random draw of a run comes from ``np.random.default_rng([seed,
stream, *words])``: the episode's seed, the stream (what is drawn) and
words naming the draw (a push's index, a sample's time step...). So each
draw is a pure function of the seed and its own index, whatever else the
run did, and two streams never share numbers.

=====  ===================  =================================================
value  stream               what it draws (words after the stream)
=====  ===================  =================================================
1      ``SUPPORTS``         the episode's support feet, set ``index`` (no
                            word for set 0: ``[seed, 1]``; ``sim.diagram``)
2      ``SENSOR``           a pose estimate's sensing error (the sample's
                            index; ``sim.context_sensor``)
3      ``PUSH_DIRECTION``   a push's direction error (the push's index;
                            ``sim.push_executor``)
4      ``CONTROLLER``       a controller's own choices (the time in steps of
                            its period; ``sim.switching_controller``)
5      ``SUPPORT_CHANGE``   the feet set taken at a re-sampling (how many
                            changes came before; ``sim.episode``)
6      ``TRIAL_SUPPORTS``   a trial world's feet, sample ``j`` (as
                            ``SUPPORTS``; ``sim.trials``)
7      ``TRIAL_DIRECTION``  the direction errors of a rule's trials (the
                            context, :attr:`ContextKey.stream_word`;
                            ``sim.trials``)
8      ``ESTIMATOR``        the pose filter's draws (the update's index;
                            ``sim.pose_estimator``)
10     ``TIMESTEP_BENCH``   ``benchmarks/bench_timestep.py``'s direction
                            errors (word ``0``)
=====  ===================  =================================================

The values are those the episodes were recorded with: changing one changes
every run's numbers.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stream(IntEnum):
    """The second word of every ``default_rng`` seed (see the module's table)."""

    SUPPORTS = 1
    SENSOR = 2
    PUSH_DIRECTION = 3
    CONTROLLER = 4
    SUPPORT_CHANGE = 5
    TRIAL_SUPPORTS = 6
    TRIAL_DIRECTION = 7
    ESTIMATOR = 8
    TIMESTEP_BENCH = 10


def stream_rng(seed: int, stream: Stream | int, *words: int) -> np.random.Generator:
    """``np.random.default_rng([seed, int(stream), *words])``: the generator
    of one draw of ``stream`` in episode ``seed``.

    The words are passed exactly as given, as they were before this module:
    the feet omit the word for set 0 (``[seed, 1]``, which numpy's
    ``SeedSequence`` takes to be ``[seed, 1, 0]``).

    >>> a = stream_rng(7, Stream.PUSH_DIRECTION, 2).random()
    >>> a == np.random.default_rng([7, 3, 2]).random()
    True
    >>> a == stream_rng(7, Stream.PUSH_DIRECTION, 3).random()
    False
    """
    return np.random.default_rng([seed, int(stream), *words])
