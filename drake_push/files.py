"""Writing output files whole or not at all, and checking beforehand that
they can be written.

A file is written under a hidden temporary name in its own folder
(``.NAME.XXXXXXXX.SUFFIX``, or ``.HASH.XXXXXXXX.SUFFIX`` when ``NAME`` is
too long for that to fit the file system's limit on a name) and renamed over
the target, so a reader sees the old file or the new one, never a part. A
writer killed before the rename leaves its temporary behind: nothing reads
hidden files, and the next write of the same file removes temporaries older
than :data:`STALE_AFTER_S` (a younger one may be another writer's, still at
work).

Pure Python; imports no pydrake.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

#: A temporary older than this (s) was left by a writer that was killed.
STALE_AFTER_S = 3600.0
#: The longest name most file systems take (bytes), when ``pathconf`` cannot say.
DEFAULT_NAME_MAX = 255
#: The longest path, when ``pathconf`` cannot say.
DEFAULT_PATH_MAX = 4096
#: ``tempfile.mkstemp``'s random part: 8 characters of ``[a-z0-9_]``.
_RANDOM = r"[a-z0-9_]{8}"
_RANDOM_LENGTH = 8


class OutputPathError(ValueError):
    """An output file that cannot be written; the message says why."""


def name_max(folder: str | os.PathLike) -> int:
    """The longest file name (bytes) the file system under ``folder`` takes."""
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return DEFAULT_NAME_MAX


def temporary_affixes(path: str | os.PathLike, limit: int = DEFAULT_NAME_MAX) -> tuple[str, str]:
    """The prefix and suffix of ``path``'s temporary names, chosen so that
    prefix + 8 random characters + suffix fits in ``limit`` bytes. The
    suffix is ``path``'s own (``np.savez`` appends ``.npz`` to a name without
    it), unless it is too long itself; a name too long to be kept whole is
    replaced by its hash, so the same target always gets the same prefix.

    >>> temporary_affixes("out/rules.npz")
    ('.rules.npz.', '.npz')
    >>> prefix, suffix = temporary_affixes("x" * 250 + ".json")
    >>> len(prefix), suffix
    (18, '.json')
    """
    name = Path(path).name
    suffix = Path(path).suffix
    prefix = f".{name}."
    if len(os.fsencode(prefix + suffix)) + _RANDOM_LENGTH <= limit:
        return prefix, suffix
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:16]
    prefix = f".{digest}."
    if len(os.fsencode(prefix + suffix)) + _RANDOM_LENGTH > limit:
        suffix = ""
    return prefix, suffix


def _target(path: str | os.PathLike) -> Path:
    """Where writing ``path`` lands: a symbolic link's target (so the link is
    kept, and the temporary is made in the folder the rename happens in)."""
    return Path(os.path.abspath(path)).resolve()


def remove_stale_temporaries(path: str | os.PathLike, older_than_s: float = STALE_AFTER_S) -> int:
    """Removes the temporaries of ``path`` left by killed writers (older than
    ``older_than_s``); returns how many. Errors are ignored: this is tidying."""
    target = _target(path)
    folder = target.parent
    prefix, suffix = temporary_affixes(target, name_max(folder))
    pattern = re.compile(re.escape(prefix) + _RANDOM + re.escape(suffix))
    now = time.time()
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for entry in entries:
        if not pattern.fullmatch(entry.name):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and now - entry.stat().st_mtime > older_than_s:
                os.unlink(entry.path)
                removed += 1
        except OSError:
            pass
    return removed


def write_atomically(path: str | os.PathLike, write: Callable[[str], object]) -> None:
    """Calls ``write(temporary_path)`` on a temporary file in ``path``'s
    folder, then renames it to ``path``, so a failure (or an interrupt)
    leaves no half-written file and no temporary. The file gets the usual
    permissions (``0o666`` less the umask), not ``mkstemp``'s private ones.
    A symbolic link at ``path`` is kept, and its target written."""
    target = _target(path)
    folder = target.parent
    remove_stale_temporaries(target)
    prefix, suffix = temporary_affixes(target, name_max(folder))
    handle, temporary = tempfile.mkstemp(dir=folder, prefix=prefix, suffix=suffix)
    os.close(handle)
    try:
        write(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` with :func:`write_atomically`."""
    write_atomically(path, lambda target: Path(target).write_text(text))


def check_output_path(path: str | os.PathLike, reserve: int = 0) -> Path:
    """Checks that :func:`write_atomically` can write ``path``, before any
    work is done for it: it is not a folder or another kind of non-regular
    file, its folder exists and is writable, and its name (plus ``reserve``
    bytes, for a sibling such as a ``.lock`` file) fits the file system.
    Returns where the write lands (symbolic links followed).

    Raises:
        OutputPathError: why it cannot be written, in a few words.
    """
    text = os.fspath(path)
    if not text.strip():
        raise OutputPathError("an empty file name")
    try:
        target = _target(path)
        folder = target.parent
        limit = name_max(folder) if folder.is_dir() else DEFAULT_NAME_MAX
        length = len(os.fsencode(target.name))
        if length + reserve > limit:
            raise OutputPathError(
                f"the file name is too long ({length} bytes"
                + (f" and {reserve} for its lock file" if length <= limit else "")
                + f"; at most {limit})"
            )
        if len(os.fsencode(str(target))) + reserve >= DEFAULT_PATH_MAX:
            raise OutputPathError(f"the path is too long (at most {DEFAULT_PATH_MAX} bytes)")
        if target.is_dir():
            raise OutputPathError("is a folder")
        if target.exists() and not target.is_file():
            raise OutputPathError("not a regular file (outputs are written by renaming over them)")
        if not folder.is_dir():
            raise OutputPathError(f"the folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputPathError(f"the folder {folder} is not writable")
        if target.exists() and not os.access(target, os.W_OK):
            raise OutputPathError("the file is read-only")
    except OSError as error:
        if error.errno == errno.ENAMETOOLONG:
            raise OutputPathError("the file name is too long") from None
        raise OutputPathError(error.strerror or str(error)) from None
    return target


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file: the same path once symbolic
    links are followed, or (both existing) hard links to one file."""
    if _target(a) == _target(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output_folder(
    path: str | os.PathLike, files: Iterable[str] = (), folders: Iterable[str] = ()
) -> Path:
    """Checks, before any work, that a command can write into the folder
    ``path``: it is a folder or can be made one (nothing on the way is a
    file), a file can be created in it (a probe, removed at once, which is
    what catches ``/proc``, a read-only mount or a name too long), and each
    of ``files`` it will write there is not a folder or a read-only file,
    and each of ``folders`` not a file. Folders made for the probe are
    removed again: a check leaves no trace.

    Returns:
        The folder, absolute.

    Raises:
        OutputPathError: why it cannot be written, in a few words.
    """
    if not os.fspath(path).strip():
        raise OutputPathError("an empty folder name (give a folder, or . for this one)")
    if "\0" in os.fspath(path):
        raise OutputPathError("a NUL byte in the name")
    folder = Path(os.path.abspath(path))
    try:
        if folder.exists() and not folder.is_dir():
            raise OutputPathError("not a folder")
        missing = []
        existing = folder
        while not existing.exists():
            missing.append(existing)
            existing = existing.parent
        if not existing.is_dir():
            raise OutputPathError(f"{existing} is a file, not a folder")
        try:
            _probe(folder, missing)
        except OSError as error:
            if error.errno == errno.ENAMETOOLONG:
                raise
            raise OutputPathError(
                f"cannot {'make it' if missing else 'create a file in it'}: "
                f"{error.strerror or error}"
            ) from None
        for name in files:
            target = folder / name
            if target.is_dir():
                raise OutputPathError(f"{name} in it is a folder, where a file is to be written")
            if target.exists() and not target.is_file():
                raise OutputPathError(f"{name} in it is not a regular file")
            if target.exists() and not os.access(target, os.W_OK):
                raise OutputPathError(f"{name} in it is read-only")
        for name in folders:
            target = folder / name
            if target.exists() and not target.is_dir():
                raise OutputPathError(f"{name} in it is a file, where a folder is to be made")
    except OSError as error:
        if error.errno == errno.ENAMETOOLONG:
            raise OutputPathError("the name is too long") from None
        raise OutputPathError(error.strerror or str(error)) from None
    return folder


def _probe(folder: Path, missing: list[Path]) -> None:
    """Makes the ``missing`` folders (outermost last in the list), creates
    and removes a file in ``folder``, and removes the folders made."""
    made = []
    try:
        for path in reversed(missing):
            path.mkdir()
            made.append(path)
        handle, probe = tempfile.mkstemp(dir=folder, prefix=".write-check.")
        os.close(handle)
        os.unlink(probe)
    finally:
        for path in reversed(made):
            try:
                path.rmdir()
            except OSError:
                pass
