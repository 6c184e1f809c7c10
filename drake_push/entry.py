"""The ``drake-push`` command's entry point: :func:`drake_push.cli.main`,
with Ctrl-C handled from the first instant.

:func:`drake_push.cli.main` turns a ``KeyboardInterrupt`` into one line and
exit status 130, but only once ``drake_push.cli`` is imported; importing it
(numpy, YAML, the shape library) takes most of a second, and a Ctrl-C in
that time would print a traceback. This module imports nothing of its own
(the package itself loads lazily), so the console script spends no time
outside this ``try``.
"""

from __future__ import annotations

import sys

#: 128 + SIGINT, as shells report it (``drake_push.cli.EXIT_INTERRUPTED``).
EXIT_INTERRUPTED = 130


def main() -> int:
    try:
        from drake_push.cli import main as cli_main

        return cli_main()
    except KeyboardInterrupt:
        print("drake-push: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
