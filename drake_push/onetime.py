"""The one-time work of a first run, said as it happens.

A fresh install compiles the pushing mechanics (numba,
:mod:`drake_push.mechanics.push`) and the planner's kernels ahead of time
(:mod:`drake_push.planning.compiled`), and builds the learned controller's
forward table for each part (:func:`drake_push.control.factory.learned_table`).
Each takes seconds, once, and a command that sat silent through them would
look hung. So each is wrapped in :func:`step`, which tells the command's
progress reporter (set with :func:`report_to`: ``drake-push run`` sets its
``[task] ...`` lines) what is being done and roughly how long it takes, and
then how long it took. With no reporter (a notebook, a sweep's worker), the
steps are silent.

    >>> lines = []
    >>> previous = report_to(lines.append)
    >>> with step("sorting the socks", "about 1 s"):
    ...     pass
    >>> _ = report_to(previous)
    >>> lines[0]
    'one-time: sorting the socks (about 1 s) ...'
    >>> lines[1].startswith("one-time: sorting the socks: done in ")
    True

Work done in another process (:mod:`drake_push.firstrun`) is waited for
where it is needed: the code that needs it calls :func:`need` with its name,
which returns at once unless someone registered a wait for that name with
:func:`expect`.

    >>> waited = []
    >>> expect("socks", lambda: waited.append("socks"))
    >>> need("socks"); need("socks"); need("shoes")
    >>> waited
    ['socks']
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator

Reporter = Callable[[str], None]

_reporter: Reporter | None = None
_expected: dict[str, Callable[[], None]] = {}


def report_to(reporter: Reporter | None) -> Reporter | None:
    """Sends the one-time steps' lines to ``reporter`` (None: nowhere), and
    returns the reporter it replaces."""
    global _reporter
    previous, _reporter = _reporter, reporter
    return previous


def say(line: str) -> None:
    """One line to the reporter, if there is one."""
    if _reporter is not None:
        _reporter(f"one-time: {line}")


@contextlib.contextmanager
def step(what: str, about: str) -> Iterator[None]:
    """Announces ``what`` (with ``about``, its rough cost and how often it
    happens) before the block, and its duration after it."""
    say(f"{what} ({about}) ...")
    started = time.perf_counter()
    yield
    say(f"{what}: done in {time.perf_counter() - started:.1f} s")


def expect(name: str, wait: Callable[[], None] | None) -> None:
    """Registers ``wait`` as what :func:`need` of ``name`` calls (once);
    None forgets it."""
    if wait is None:
        _expected.pop(name, None)
    else:
        _expected[name] = wait


def need(name: str) -> None:
    """Waits for the work called ``name`` if another process is doing it."""
    wait = _expected.pop(name, None)
    if wait is not None:
        wait()
