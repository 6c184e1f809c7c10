"""SIGTERM raised as an exception, as Python raises ``KeyboardInterrupt``
for SIGINT, so that a terminated command unwinds as an interrupted one
does: its ``finally`` blocks end its workers and remove its scratch
folders. Shared by the console script's entry (:mod:`drake_push.entry`) and
:func:`drake_push.cli.main`; it imports nothing."""

from __future__ import annotations

#: Whether SIGTERM has arrived in this process (once :func:`on_sigterm` is
#: its handler).
terminated = False


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Python raises ``KeyboardInterrupt`` for SIGINT."""


def on_sigterm(signum, frame):
    """The SIGTERM handler: notes it, and raises :class:`Terminated`."""
    global terminated
    terminated = True
    raise Terminated


__all__ = ["Terminated", "on_sigterm"]
