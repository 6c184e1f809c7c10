"""Writing output files whole or not at all.

Pure Python; imports no pydrake.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | os.PathLike, write: Callable[[str], object]) -> None:
    """Calls ``write(temporary_path)`` on a temporary file in ``path``'s
    folder, then renames it to ``path``, so a failure leaves no half-written
    file. The file gets the usual permissions (``0o666`` less the umask), not
    ``mkstemp``'s private ones."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(
        dir=path.resolve().parent, prefix=f".{path.name}.", suffix=path.suffix
    )
    os.close(handle)
    try:
        write(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` with :func:`write_atomically`."""
    write_atomically(path, lambda target: Path(target).write_text(text))
