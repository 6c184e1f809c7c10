"""The ``drake-push`` command's entry point: :func:`drake_push.cli.main`,
with Ctrl-C and SIGTERM handled from the first instant.

:func:`drake_push.cli.main` turns a ``KeyboardInterrupt`` into one line and
exit status 130, but only once ``drake_push.cli`` is imported; importing it
(numpy, YAML, the shape library) takes most of a second, and a Ctrl-C in
that time would print a traceback. Worse, an interrupt inside a C
extension's import can come out as another exception: numpy reports it as
an ``ImportError`` of its C core. So this module, which imports nothing of
its own (the package loads lazily), notes that SIGINT arrived before it
raises ``KeyboardInterrupt`` as Python's own handler does, and whatever
then ends the command is reported as the interrupt it was. SIGTERM is
handled the same way, raising :class:`~drake_push.interrupts.Terminated`
(a ``KeyboardInterrupt``, so that the command unwinds as on Ctrl-C: its
workers ended, its scratch removed): one line and exit status 143, not a
silent death on the default action while the package loads. Besides the
lazy package, it imports only :mod:`drake_push.interrupts`, which imports
nothing.
"""

from __future__ import annotations

import signal
import sys
import threading

from drake_push import interrupts
from drake_push.interrupts import Terminated, on_sigterm

#: 128 + SIGINT, as shells report it (``drake_push.cli.EXIT_INTERRUPTED``).
EXIT_INTERRUPTED = 130
#: 128 + SIGTERM (``drake_push.cli.EXIT_TERMINATED``).
EXIT_TERMINATED = 143

_interrupted = False


def _on_sigint(signum, frame):
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def _install() -> None:
    """The handlers, in place of Python's own only: a shell that started the
    command in the background set SIGINT to be ignored, and it stays so."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, on_sigterm)


def main() -> int:
    try:
        _install()
        from drake_push.cli import main as cli_main

        return cli_main()
    except BaseException as error:
        if not (_interrupted or interrupts.terminated or isinstance(error, KeyboardInterrupt)):
            raise
        terminated = interrupts.terminated or isinstance(error, Terminated)
        print(f"drake-push: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
