"""The names a scenario file, the command line and the builder take, each
defined once: the controllers and the local-context neighbourhoods.

It sits at the bottom of the house, beside ``scenario.py``, so the scenario
loader and the command line's parser can check a name without importing
the controllers (``drake-push plan`` imports nothing from
``drake_push.control``); :mod:`drake_push.control.factory` and
:mod:`drake_push.control.context` export these same values.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The free-space controllers (``drake_push.control.factory.make_controller``).
FREE_SPACE_CONTROLLERS = ("handcoded", "geometric", "learned")
#: The local-context switching controller: a learned rule per context met.
CONTEXT_CONTROLLER = "context"
#: Every controller name a run (``make_diagram``, ``drake-push run``) takes.
CONTROLLER_NAMES = (*FREE_SPACE_CONTROLLERS, CONTEXT_CONTROLLER)


def check_controller(name: str, known: Sequence[str] = CONTROLLER_NAMES) -> str:
    """``name`` if it is one of ``known``.

    >>> check_controller("learned")
    'learned'
    >>> check_controller("context", FREE_SPACE_CONTROLLERS)
    Traceback (most recent call last):
    ...
    ValueError: unknown controller 'context'; known: handcoded, geometric, learned

    Raises:
        ValueError: naming the known controllers, for any other name.
    """
    if name not in known:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(known)}")
    return name


#: The six orthogonal neighbours of a cell, in the order of the context's bits.
ORTHOGONAL_NEIGHBOURS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)

#: Every cell around one (the 26 of its 3 x 3 x 3 block).
FULL_NEIGHBOURS = np.array(
    [
        [i, j, k]
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) != (0, 0, 0)
    ],
    dtype=np.int64,
)

#: Neighbourhoods (``(K, 3)`` cell offsets, in the order of the context's
#: bits) by the names ``context.neighbourhood`` takes: the paper's
#: orthogonal six, all 26, or the orthogonal ones one and two cells deep.
NEIGHBOURHOODS = {
    "orthogonal": ORTHOGONAL_NEIGHBOURS,
    "full": FULL_NEIGHBOURS,
    "deep": np.concatenate([ORTHOGONAL_NEIGHBOURS, 2 * ORTHOGONAL_NEIGHBOURS]),
}
#: The neighbourhoods' names, in order.
NEIGHBOURHOOD_NAMES = tuple(NEIGHBOURHOODS)
