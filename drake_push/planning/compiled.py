"""The planner's compiled loops (:mod:`drake_push.planning.kernels`), called
without importing numba.

Importing numba and loading its JIT cache costs about a second and a half
of a ``drake-push plan`` process that plans in 20 ms. So the kernels are
compiled ahead of time, once per install, by numba's AOT compiler
(``numba.pycc``) into an extension module, and a process only imports that
(about a millisecond). The extension is built from the same source as the
JIT functions, by the same compiler, so it computes the same values
(``tests/test_startup.py`` checks plans from both against each other).

Where it lives: ``__pycache__`` next to this file, or, if that folder cannot
be written, ``$XDG_CACHE_HOME/drake_push`` (``~/.cache/drake_push``);
``DRAKE_PUSH_KERNEL_DIR`` overrides both. Its name carries a hash of the
kernels' source, the export table below, numba's and numpy's versions and
the Python ABI, so a change to any of them builds a new one (in about 20 s,
the first time a kernel is called; ``python -m drake_push.planning.compiled``
builds it on purpose). Builds are written under a temporary name and
renamed into place, so processes that build at once do not see half a file;
builds of other keys are removed after a week (:data:`STALE_AFTER`).

An AOT function checks nothing about its arguments (a float64 array passed
where it wants int32 is read as int32), so every call is checked here
against the exported signatures: exact dtypes, dimensions, C order,
writable arrays, and scalars of the type the JIT would have typed them as.
A call that matches none, like every call when the extension cannot be
built (no C compiler: the reason is kept in a ``.failed`` file next to where
the extension would be, and not retried) or when ``DRAKE_PUSH_KERNELS=jit``,
runs the numba JIT function instead, exactly as before.
``DRAKE_PUSH_KERNELS=aot`` makes a failed build an error.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
import zlib
from pathlib import Path

import numpy as np

#: Marks the index arrays (parents, heap, positions): int32 for grids under
#: 2**31 cells, int64 above; each kernel that takes them is exported twice.
INDEX = "index"

_ARRAY, _SCALAR = "array", "scalar"


def _a(dtype: str, ndim: int = 1):
    return (_ARRAY, dtype, ndim)


_F8, _I8 = (_SCALAR, "f8"), (_SCALAR, "i8")
_X = _a(INDEX)

#: name -> (return type, argument types): the signatures the planner calls
#: the kernels with (numba typed exactly these in the JIT cache).
EXPORTS: dict[str, tuple[str, tuple]] = {
    "rekey": ("void", (_X, _X, _a("f8"), _a("f8"), _a("i8"), _I8, _I8, _I8, _F8, _F8)),
    "seed": ("void", (_I8, _a("f8"), _a("f8"), _X, _a("i1"), _X, _X, _a("i8"))),
    "seed_many": (
        "void",
        (_a("i8"), _a("f8"), _a("f8"), _a("f8"), _X, _a("i1"), _X, _X, _a("i8")),
    ),
    "run": (
        "b1",
        (
            _a("b1"),
            _a("i8"),
            _a("i8", 2),
            _a("f8"),
            _I8,
            _I8,
            _I8,
            _a("i1"),
            _a("f8"),
            _a("f8"),
            _X,
            _a("i1"),
            _X,
            _X,
            _a("i8"),
            _F8,
            _F8,
            _a("i8"),
        ),
    ),  # fmt: skip
    "path_cells": ("i8", (_X, _I8)),
    "walk_parents": ("i8", (_X, _I8, _a("i8"))),
    "segment_free": (
        "b1",
        (_a("b1"), _a("i8"), _F8, _F8, _F8, _F8, _F8, _a("f8"), _a("f8")),
    ),
    "shortcut": (
        "i8",
        (_a("b1"), _a("i8"), _F8, _F8, _F8, _F8, _F8, _a("f8", 2), _a("b1")),
    ),
    "clearance_many": (
        "void",
        (
            _a("f8", 2),
            _a("f8", 2),
            _a("f8", 2),
            _a("i8"),
            _a("f8", 2),
            _a("i8"),
            _a("f8"),
            _a("f8"),
        ),
    ),
    "segments_clear": (
        "void",
        (
            _a("f8"),
            _a("f8", 2),
            _a("i8"),
            _F8,
            _a("f8", 2),
            _a("f8", 2),
            _a("i8"),
            _a("f8", 2),
            _a("i8"),
            _a("f8"),
            _a("b1"),
        ),
    ),  # fmt: skip
    "_hull_normals": ("f8[:, :, ::1]", (_a("f8", 3),)),
    "_raster": ("void", (_a("b1", 3), _a("f8", 3), _a("f8", 2), _F8, _F8, _F8, _a("i8"))),
}

_DTYPES = {
    "b1": np.dtype(np.bool_),
    "i1": np.dtype(np.int8),
    "i4": np.dtype(np.int32),
    "i8": np.dtype(np.int64),
    "f8": np.dtype(np.float64),
}


def _variants(name: str) -> list[tuple[str, tuple]]:
    """(exported name, concrete argument types) of one kernel."""
    _, args = EXPORTS[name]
    if _X not in args:
        return [(name, args)]
    return [
        (f"{name}__{index}", tuple(_a(index) if a == _X else a for a in args))
        for index in ("i4", "i8")
    ]


def _numba_signature(result: str, args: tuple) -> str:
    def one(a) -> str:
        if a[0] == _SCALAR:
            return a[1]
        _, dtype, ndim = a
        return f"{dtype}[{', '.join([':'] * (ndim - 1) + ['::1'])}]"

    return f"{result}({', '.join(one(a) for a in args)})"


def _matches(values: tuple, args: tuple) -> bool:
    """Whether ``values`` fit a variant's argument types exactly. It runs
    before every kernel call (a re-plan makes about 30), so the cheap tests
    come first: a dtype is nearly always the canonical instance, and the
    flags object is made once."""
    if len(values) != len(args):
        return False
    for value, a in zip(values, args):
        if a[0] == _ARRAY:
            if type(value) is not np.ndarray or value.ndim != a[2]:
                return False
            dtype = _DTYPES[a[1]]
            if value.dtype is not dtype and value.dtype != dtype:
                return False
            flags = value.flags
            if not (flags.c_contiguous and flags.writeable):
                return False
        elif a[1] == "f8":
            if type(value) is not float and type(value) is not np.float64:
                return False
        elif type(value) is not int and type(value) is not np.int64:
            return False
    return True


_PACKAGE_DIR = Path(__file__).resolve().parent
_PREFIX = "_planning_kernels_"


def _key() -> str:
    """What the extension depends on: the kernels' source, the export table,
    numba's and numpy's versions, the Python ABI and the platform; as 64
    bits (CRC-32 and Adler-32: hashlib's import alone costs 10 ms)."""
    parts = [(_PACKAGE_DIR / "kernels.py").read_bytes(), repr(sorted(EXPORTS.items())).encode()]
    parts.append(b"wrappers release the GIL")  # how build() compiles them
    spec = importlib.util.find_spec("numba")
    if spec is not None and spec.origin is not None:
        version_file = Path(spec.origin).parent / "_version.py"
        parts.append(version_file.read_bytes() if version_file.exists() else b"?")
    for part in (np.__version__, sys.implementation.cache_tag, sys.platform, os.uname().machine):
        parts.append(part.encode())
    data = b"\0".join(parts)
    return f"{zlib.crc32(data):08x}{zlib.adler32(data):08x}"


def _directories() -> list[Path]:
    if os.environ.get("DRAKE_PUSH_KERNEL_DIR"):
        return [Path(os.environ["DRAKE_PUSH_KERNEL_DIR"])]
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return [_PACKAGE_DIR / "__pycache__", cache / "drake_push"]


def module_name() -> str:
    return _PREFIX + _key()


def _suffix() -> str:
    return importlib.machinery.EXTENSION_SUFFIXES[0]


def _find(name: str) -> Path | None:
    for directory in _directories():
        path = directory / (name + _suffix())
        if path.exists():
            return path
    return None


def _import(name: str, path: Path):
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def build(directory: Path | None = None) -> Path:
    """Compiles the kernels ahead of time into the extension module (about
    20 s) and returns its path. Raises if numba or a C compiler is missing."""
    import shutil
    import tempfile
    import warnings

    name = module_name()
    targets = [Path(directory)] if directory is not None else _directories()
    last_error: Exception | None = None
    for target in targets:
        try:
            target.mkdir(parents=True, exist_ok=True)
            scratch = Path(tempfile.mkdtemp(prefix=".build-", dir=target))
        except OSError as error:
            last_error = error
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pycc's pending deprecation
                from numba.pycc import CC

                from drake_push.planning import kernels

                _release_the_gil()
                cc = CC(name)
                cc.output_dir = str(scratch)
                cc.verbose = False
                for kernel, (result, _) in EXPORTS.items():
                    function = getattr(kernels, kernel).py_func
                    for exported, args in _variants(kernel):
                        cc.export(exported, _numba_signature(result, args))(function)
                cc.compile()
            built = scratch / (name + _suffix())
            final = target / built.name
            os.replace(built, final)
            _remove_stale(target, name)
            return final
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    raise OSError(f"no writable folder for the compiled kernels: {last_error}")


def _release_the_gil() -> None:
    """Makes numba's ahead-of-time compiler emit wrappers that release the
    GIL around each call, as ``nogil=True`` makes the JIT's do.

    ``numba.pycc`` compiles every export with a default ``Flags()`` and has no
    option for it, so its module's ``Flags`` is replaced (in this process,
    which only builds) by one whose ``release_gil`` defaults to true. Without
    it the kernels would run with the GIL held, and the planner's worker
    thread would stop the simulation's Python while it searches.
    """
    from numba.pycc import compiler

    if getattr(compiler.Flags, "releases_gil", False):
        return

    class ReleasingFlags(compiler.Flags):
        releases_gil = True

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    compiler.Flags = ReleasingFlags


#: Builds of other keys are removed once they are this old (s): a process
#: still running an older source (or another checkout sharing the folder)
#: keeps its own build meanwhile instead of rebuilding it, and removing this
#: one, in turn.
STALE_AFTER = 7 * 24 * 3600.0


def _remove_stale(directory: Path, keep: str) -> None:
    import time

    for old in directory.glob(_PREFIX + "*"):
        if old.name.startswith(keep):
            continue
        try:
            if time.time() - old.stat().st_mtime > STALE_AFTER:
                old.unlink()
        except OSError:
            pass


class _Backend:
    """The exported functions of the extension, or ``None`` for the JIT."""

    def __init__(self) -> None:
        self.module = None
        self.reason = ""
        self.fallbacks = 0


_backend: _Backend | None = None

#: What the one-time build costs, for the line that announces it (measured
#: on this project's 2-core machine: 27 s beside other work, load 2.4).
BUILD_COST = "once per install, about 20-30 s"


def _mode() -> str:
    mode = os.environ.get("DRAKE_PUSH_KERNELS", "auto")
    if mode not in ("auto", "aot", "jit"):
        raise ValueError(f"DRAKE_PUSH_KERNELS must be auto, aot or jit, not {mode!r}")
    return mode


def _failure_marker(name: str) -> Path | None:
    return next(
        (d / f"{name}.failed" for d in _directories() if (d / f"{name}.failed").exists()), None
    )


_deferred: str | None = None


def missing() -> bool:
    """Whether the extension is still to be built in this install: it is
    not there, no earlier build failed here, and the JIT is not asked for."""
    if _mode() == "jit" or (_backend is not None and _backend.module is not None):
        return False
    name = module_name()
    return _find(name) is None and _failure_marker(name) is None


def defer(reason: str | None) -> None:
    """This process plans with the JIT instead of building a missing
    extension: another process is building it (a first ``drake-push run``
    compiles the used kernels by JIT in less time than the whole build
    takes, while a second process builds the extension for the next runs).
    An extension already there is still loaded; None undoes it (and a JIT
    chosen for that reason is dropped: the next call loads the extension
    the other process built)."""
    global _deferred, _backend
    if reason is None and _backend is not None and _backend.module is None:
        if _deferred is not None and _backend.reason == _deferred:
            _backend = None
    _deferred = reason


def backend() -> _Backend:
    """Loads the extension (building it if it is missing, unless
    :func:`defer` said another process builds it) once per process."""
    global _backend
    if _backend is not None:
        return _backend
    b = _Backend()
    mode = _mode()
    if mode == "jit":
        b.reason = "DRAKE_PUSH_KERNELS=jit"
    else:
        name = module_name()
        path = _find(name)
        marker = _failure_marker(name)
        if path is None and _deferred is not None:
            b.reason = _deferred
        elif path is None and (marker is None or mode == "aot"):
            try:
                from drake_push import onetime

                with onetime.step("compiling the planner's kernels ahead of time", BUILD_COST):
                    path = build()
            except Exception as error:  # no compiler, no numba.pycc, ...
                if mode == "aot":
                    raise
                b.reason = f"building the compiled kernels failed: {error!r}"
                _remember_failure(name, b.reason)
        elif path is None:
            b.reason = marker.read_text().strip()
        if path is not None:
            b.module = _import(name, path)
    _backend = b
    return b


def _remember_failure(name: str, reason: str) -> None:
    for directory in _directories():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            (directory / f"{name}.failed").write_text(reason + "\n")
            return
        except OSError:
            continue


class Kernel:
    """One kernel: the AOT function whose signature the arguments match, or
    the numba JIT function (imported on first need)."""

    def __init__(self, name: str):
        self.__name__ = self.name = name
        self._variants = _variants(name)
        self._jit = None

    def jit(self):
        if self._jit is None:
            from drake_push.planning import kernels

            self._jit = getattr(kernels, self.name)
        return self._jit

    def __call__(self, *args):
        b = _backend if _backend is not None else backend()
        if b.module is not None:
            for exported, types in self._variants:
                if _matches(args, types):
                    return getattr(b.module, exported)(*args)
            b.fallbacks += 1
        return self.jit()(*args)

    def __repr__(self) -> str:
        return f"<compiled kernel {self.name}>"


def describe() -> str:
    b = backend()
    if b.module is not None:
        return f"ahead-of-time extension {b.module.__file__}"
    return f"numba JIT ({b.reason})"


if __name__ == "__main__":
    path = build()
    print(f"built {path}")
