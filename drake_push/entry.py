"""The ``drake-push`` command's entry point: :func:`drake_push.cli.main`,
with Ctrl-C handled from the first instant.

:func:`drake_push.cli.main` turns a ``KeyboardInterrupt`` into one line and
exit status 130, but only once ``drake_push.cli`` is imported; importing it
(numpy, YAML, the shape library) takes most of a second, and a Ctrl-C in
that time would print a traceback. Worse, an interrupt inside a C
extension's import can come out as another exception: numpy reports it as
an ``ImportError`` of its C core. So this module, which imports nothing of
its own (the package loads lazily), notes that SIGINT arrived before it
raises ``KeyboardInterrupt`` as Python's own handler does, and whatever
then ends the command is reported as the interrupt it was.
"""

from __future__ import annotations

import signal
import sys

#: 128 + SIGINT, as shells report it (``drake_push.cli.EXIT_INTERRUPTED``).
EXIT_INTERRUPTED = 130

_interrupted = False


def _on_sigint(signum, frame):
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def main() -> int:
    try:
        # Only in place of Python's own handler: a shell that started the
        # command in the background set SIGINT to be ignored, and it stays so.
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _on_sigint)
        from drake_push.cli import main as cli_main

        return cli_main()
    except BaseException as error:
        if not (_interrupted or isinstance(error, KeyboardInterrupt)):
            raise
        print("drake-push: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
