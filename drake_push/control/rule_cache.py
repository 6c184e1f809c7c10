"""The user's cache of context rules: learning paid once per part and physics.

A rule (:class:`~drake_push.control.context.ContextRule`) is learnt by trials
in the simulated world, 7 to 18 s each. :class:`RuleCache` keeps every rule
learnt, so that a later run of the same part under the same physics, on any
task, finds it instead of learning it again (``drake-push run --controller
context`` uses it unless given ``--rules FILE`` or ``--no-cache``).

Where: ``$DRAKE_PUSH_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/drake_push``
(``~/.cache/drake_push`` when ``XDG_CACHE_HOME`` is unset or not absolute,
as the XDG convention says), or a folder given explicitly. Layout::

    <root>/rules/<physics key>/physics.json                    what the key hashes
    <root>/rules/<physics key>/<part>-<neighbourhood>-<code>-<sector>.npz

one :class:`~drake_push.control.context.RuleLibrary` of one rule per file,
written whole or not at all (:func:`drake_push.files.write_atomically`). Two
runs at once never lose each other's rules: distinct rules are distinct files,
and the same rule written twice is one whole file either way (the last write
wins; so these files are written without :meth:`RuleLibrary.save`'s merge
and its lock file). A file that cannot be read, that fails the library's
validation (:class:`~drake_push.control.context.RuleFileError`: damaged,
wrong shapes, NaN, ...), or that does not hold exactly the rule its name
says, is skipped with a one-line warning naming it; the rest load.

The **physics key** (:func:`physics_key`) is a hash of everything that
changes a trial's outcome, so a different part or different physics never
reuses a rule: the scenario's ``object`` (polygon, height, mass; not the
shape's name), ``physics`` (plant config, supports, foot radius, friction,
hydroelastic moduli, dissipation, obstacle height, support re-sampling),
``pusher``, ``actions``, ``noise`` and ``context`` settings, hashed field by
field so a field added to those dataclasses is included without a change
here (the action set over the other parameters of
:func:`~drake_push.control.actions.generate_actions`); the rule file format;
the installed Drake version; and :data:`TRIAL_MODEL_VERSION`. Excluded, so
that rules carry across tasks of one part as in the paper
(:data:`EXCLUDED_FIELDS`): the task's ``name``, ``description`` and
``source``, its ``bounds``, ``obstacles`` and their scheduled ``changes``,
``start`` and ``goal``, its ``tolerance``, ``planner`` and ``run`` budget
settings, the object's ``shape`` name, and ``context.relearn``, ``context.relearn_distance`` and
``context.refine`` (when a run learns a rule again or refines it, not what a
trial does), and ``estimation`` (how the run estimates the pose; a trial
places its part itself). The episode's seed is not in the key either: a rule is
meant to serve every episode of its part.

This module is pure Python and numpy; it imports no pydrake.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drake_push.control.actions import generate_actions
from drake_push.control.context import LIBRARY_FORMAT, ContextKey, ContextRule, RuleLibrary
from drake_push.files import write_text_atomically
from drake_push.polygon import Polygon
from drake_push.scenario import Scenario

#: Bump when the trial code (``drake_push/sim/trials.py``, the world it
#: builds, the executor's push or the learner) changes what a trial measures:
#: every cached rule is then learnt again. 3: the feet meet only the table
#: (they used to touch walls and the pusher where they poked out of the
#: part's side), with point-contact feet and 10 ms steps by default.
TRIAL_MODEL_VERSION = 3

#: Environment variable naming the cache's root folder.
CACHE_DIR_VARIABLE = "DRAKE_PUSH_CACHE_DIR"

#: The scenario's top-level fields that go into the physics key.
INCLUDED_FIELDS = ("object", "physics", "pusher", "actions", "noise", "context")
#: The fields left out (layout, task and budget: rules carry across them).
EXCLUDED_FIELDS = (
    "name",
    "description",
    "source",
    "bounds",
    "obstacles",
    # Obstacles scheduled to move, come or go: layout, as ``obstacles`` is.
    "changes",
    "start",
    "goal",
    "tolerance",
    "planner",
    "run",
    "object.shape",
    # When a rule is learnt again is the run's business, not the trial's.
    "context.relearn",
    "context.relearn_distance",
    # Refining rules by the run's pushes is the run's business too.
    "context.refine",
    # How the run estimates the pose: a trial places the part itself.
    "estimation",
)

#: Hex digits of the physics key (a folder name).
KEY_LENGTH = 16

Warn = Callable[[str], None]


def _warn_to_stderr(message: str) -> None:
    print(f"drake-push: warning: {message}", file=sys.stderr, flush=True)


class CacheDirError(ValueError):
    """A cache folder that cannot even be named (``~nouser``, a NUL byte):
    the message says which and why."""


def _expanded(text: str, where: str) -> Path:
    """``text`` as a folder, ``~`` and ``~user`` expanded.

    Raises:
        CacheDirError: a ``~user`` of no such user, or a NUL byte.
    """
    if "\0" in text:
        raise CacheDirError(f"{where}: a NUL byte in the folder's name")
    try:
        return Path(text).expanduser()
    except RuntimeError:  # pathlib: "Could not determine home directory"
        user = text.split(os.sep, 1)[0]
        raise CacheDirError(
            f"{where} {text[:80]}: {user} names no user with a home folder"
        ) from None


def default_cache_dir(environ: os._Environ | dict | None = None) -> Path:
    """The cache's root: ``$DRAKE_PUSH_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/drake_push``, else ``~/.cache/drake_push``.

    >>> default_cache_dir({"DRAKE_PUSH_CACHE_DIR": "/tmp/c", "XDG_CACHE_HOME": "/x"})
    PosixPath('/tmp/c')
    >>> default_cache_dir({"XDG_CACHE_HOME": "/x"})
    PosixPath('/x/drake_push')
    """
    environ = os.environ if environ is None else environ
    explicit = environ.get(CACHE_DIR_VARIABLE, "")
    if explicit:
        return _expanded(explicit, f"${CACHE_DIR_VARIABLE}")
    xdg = environ.get("XDG_CACHE_HOME", "")
    if xdg and os.path.isabs(xdg):  # XDG: a relative path is to be ignored
        return Path(xdg) / "drake_push"
    return _expanded("~", "the home folder") / ".cache" / "drake_push"


def cache_dir_source(environ: os._Environ | dict | None = None) -> str:
    """Where :func:`default_cache_dir` took the folder from (for messages)."""
    environ = os.environ if environ is None else environ
    if environ.get(CACHE_DIR_VARIABLE, ""):
        return f"${CACHE_DIR_VARIABLE}"
    xdg = environ.get("XDG_CACHE_HOME", "")
    return "$XDG_CACHE_HOME" if xdg and os.path.isabs(xdg) else "the default ~/.cache"


def _plain(value: Any) -> Any:
    """``value`` as JSON-able data, floats to 12 significant digits (so the
    last bits of a computed float do not split the cache)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Polygon):
        return _plain(np.asarray(value.vertices, dtype=np.float64))
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(f"{float(value):.12g}")
    raise TypeError(f"cannot put {type(value).__name__} into the physics key")


def _action_set_parameters() -> dict[str, Any]:
    """The action set's parameters: :func:`generate_actions`' defaults (the
    polygon and the pusher radius are in the key already)."""
    parameters = inspect.signature(generate_actions).parameters
    return {
        name: p.default
        for name, p in parameters.items()
        if p.default is not inspect.Parameter.empty and name != "pusher_radius"
    }


@functools.lru_cache(maxsize=1)
def _drake_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("drake")
    except metadata.PackageNotFoundError:
        return "unknown"


def physics_description(scenario: Scenario) -> dict[str, Any]:
    """What :func:`physics_key` hashes, as plain data (also written to the
    key's folder as ``physics.json``)."""
    described: dict[str, Any] = {name: _plain(getattr(scenario, name)) for name in INCLUDED_FIELDS}
    for excluded in EXCLUDED_FIELDS:
        if "." in excluded:
            top, sub = excluded.split(".")
            described[top].pop(sub, None)
    # The plant config as it is applied (the project's defaults under the
    # scenario's fields), so a default written out is the default; a mapping:
    # order is no physics.
    described["physics"]["plant"] = _plain(scenario.physics.plant_config)
    # generate_actions' parameters, as the scenario sets them (a default set
    # keys as it did before the scenario could set it).
    described["actions"] = _plain(_action_set_parameters()) | described["actions"]
    described["library_format"] = LIBRARY_FORMAT
    described["trial_model_version"] = TRIAL_MODEL_VERSION
    described["drake"] = _drake_version()
    return described


def physics_key(scenario: Scenario) -> str:
    """A hash of everything that changes a trial's outcome (see the module's
    docstring), :data:`KEY_LENGTH` hex digits."""
    text = json.dumps(physics_description(scenario), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]


def rule_file_name(key: ContextKey) -> str:
    """The file a rule is stored in (its key, spelled safely)."""
    return f"{key.part}-{key.neighbourhood}-{int(key.code)}-{int(key.sector)}.npz"


#: The file in each physics key's folder that says what the key hashes.
PHYSICS_FILE = "physics.json"
#: The names the cache writes in a key's folder: rule files
#: (:func:`rule_file_name`), ``physics.json``, and their temporaries
#: (:func:`drake_push.files.write_atomically`).
_RULE_FILE = re.compile(r"[0-9a-f]+-[a-z_]+-\d+-\d+\.npz")
_TEMPORARY = re.compile(
    r"\.(?:[0-9a-f]+-[a-z_]+-\d+-\d+\.npz|physics\.json)\.[a-z0-9_]{8}\.(?:npz|json)"
)


def _written_by_cache(name: str) -> bool:
    return name == PHYSICS_FILE or bool(_RULE_FILE.fullmatch(name) or _TEMPORARY.fullmatch(name))


def _is_key_folder(path: Path) -> bool:
    """A physics key's folder: :data:`KEY_LENGTH` hex digits, a real folder."""
    return (
        len(path.name) == KEY_LENGTH
        and all(c in "0123456789abcdef" for c in path.name)
        and path.is_dir()
        and not path.is_symlink()
    )


def _read_description(path: Path) -> dict:
    """A key's ``physics.json``, with only the parts a listing shows and of
    the types it shows them as (a file edited by hand, or damaged, shows
    less, never fails): ``pusher.radius`` and ``physics.friction.pusher_part``."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return {}

    def number(value: Any) -> float | None:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return float(value) if ok and math.isfinite(value) and abs(value) < 1e12 else None

    def mapping(value: Any) -> dict:
        return value if isinstance(value, dict) else {}

    data = mapping(data)
    described: dict = {}
    radius = number(mapping(data.get("pusher")).get("radius"))
    if radius is not None:
        described["pusher"] = {"radius": radius}
    friction = number(mapping(mapping(data.get("physics")).get("friction")).get("pusher_part"))
    if friction is not None:
        described["physics"] = {"friction": {"pusher_part": friction}}
    return described


@dataclass(frozen=True)
class CacheEntry:
    """One physics key's folder of the cache (for listings).

    Attributes:
        key: the physics key.
        folder: its folder.
        rules: the rules that load.
        refused: files that do not (skipped).
        description: its ``physics.json`` (empty if missing or unreadable).
    """

    key: str
    folder: Path
    rules: RuleLibrary
    refused: tuple[Path, ...]
    description: dict


class RuleCache:
    """Context rules by physics key, one file per rule, under ``root/rules``.

    Args:
        root: the cache's root folder (default :func:`default_cache_dir`).
        warn: called with a one-line message for each file refused or not
            written (default: a line on stderr).

    Raises:
        CacheDirError: ``root`` (or the default) cannot be named.
    """

    def __init__(self, root: str | os.PathLike | None = None, warn: Warn | None = None):
        self.root = (
            _expanded(os.fspath(root), "--cache-dir") if root is not None else default_cache_dir()
        )
        self.warn = warn or _warn_to_stderr

    @property
    def rules_dir(self) -> Path:
        return self.root / "rules"

    def folder(self, scenario: Scenario) -> Path:
        """The folder of ``scenario``'s physics key."""
        return self.rules_dir / physics_key(scenario)

    def check_usable(self) -> None:
        """Creates the rules folder if need be.

        Raises:
            OSError: it cannot be created or written to.
        """
        self.rules_dir.mkdir(parents=True, exist_ok=True)
        if not os.access(self.rules_dir, os.W_OK | os.X_OK):
            raise PermissionError(f"{self.rules_dir}: cannot write to the folder")

    def load(self, scenario: Scenario) -> RuleLibrary:
        """Every cached rule of ``scenario``'s part and physics (an empty
        library when there is none); files that fail are skipped, warned of."""
        rules, _ = self._load_folder(self.folder(scenario))
        return rules

    def _load_folder(self, folder: Path) -> tuple[RuleLibrary, tuple[Path, ...]]:
        if not folder.is_dir():
            return RuleLibrary(), ()
        rules: list[ContextRule] = []
        refused: list[Path] = []
        for path in sorted(folder.glob("*.npz")):
            if path.name.startswith("."):
                continue  # a write in progress (or one killed mid-way)
            try:
                library = RuleLibrary.load(path)
                if len(library) != 1 or rule_file_name(library.rules[0].key) != path.name:
                    raise ValueError(f"{path}: does not hold the one rule its name says")
            except Exception as error:  # an entry that fails, whyever, is skipped
                refused.append(path)
                message = str(error) if str(path) in str(error) else f"{path}: {error!r}"
                self.warn(f"rule cache: skipped {' '.join(message.split())}")
                continue
            rules.append(library.rules[0])
        return RuleLibrary(tuple(rules)), tuple(refused)

    def store(self, scenario: Scenario, rules: RuleLibrary | Iterable[ContextRule]) -> int:
        """Writes each rule to its own file in ``scenario``'s folder (one
        already there for the same key is replaced).

        Returns:
            the number of rules written.

        Raises:
            OSError: the folder, or some of the rules, could not be written
                (the others are; the message counts both).
        """
        rules = tuple(rules.rules if isinstance(rules, RuleLibrary) else rules)
        if not rules:
            return 0
        folder = self.folder(scenario)
        folder.mkdir(parents=True, exist_ok=True)
        description = folder / PHYSICS_FILE
        if not description.exists():
            text = json.dumps(physics_description(scenario), indent=1, sort_keys=True)
            write_text_atomically(description, text + "\n")
        stored, failed = 0, []
        for rule in rules:
            path = folder / rule_file_name(rule.key)
            try:
                RuleLibrary((rule,)).save(path, merge=False)  # one rule a file: replaced
            except (OSError, ValueError) as error:  # RuleFileError is a ValueError
                failed.append((path, error))
                continue
            stored += 1
        if failed:
            path, error = failed[0]
            reason = getattr(error, "strerror", None) or str(error)
            raise OSError(
                getattr(error, "errno", None) or 0,
                f"{len(failed)} of {len(rules)} rules not written ({path.name}: {reason}); "
                f"{stored} written",
            )
        return stored

    def entries(self) -> list[CacheEntry]:
        """Every physics key in the cache, with its rules (sorted by key)."""
        if not self.rules_dir.is_dir():
            return []
        entries = []
        for folder in sorted(p for p in self.rules_dir.iterdir() if p.is_dir()):
            rules, refused = self._load_folder(folder)
            description = _read_description(folder / PHYSICS_FILE)
            entries.append(CacheEntry(folder.name, folder, rules, refused, description))
        return entries

    def clear(self, scenario: Scenario | None = None) -> int:
        """Removes the cached rules of ``scenario``'s physics key, or all of
        them: only what the cache writes (a physics key's folder, its
        ``physics.json``, its rule files and their temporaries), never
        another file. A key's folder is removed once empty; one holding a
        file of the user's is left, with that file.

        Returns:
            The number of rule files removed.
        """
        folders = [self.folder(scenario)] if scenario is not None else (
            [p for p in self.rules_dir.iterdir() if _is_key_folder(p)]
            if self.rules_dir.is_dir() else []
        )  # fmt: skip
        removed = 0
        for folder in folders:
            if not _is_key_folder(folder):
                continue
            for path in folder.iterdir():
                if path.is_file() and not path.is_symlink() and _written_by_cache(path.name):
                    path.unlink()
                    removed += path.suffix == ".npz" and not path.name.startswith(".")
            try:
                folder.rmdir()
            except OSError:  # not empty: the user's files are in it
                pass
        return removed


__all__ = [
    "CACHE_DIR_VARIABLE",
    "CacheDirError",
    "EXCLUDED_FIELDS",
    "INCLUDED_FIELDS",
    "TRIAL_MODEL_VERSION",
    "CacheEntry",
    "RuleCache",
    "cache_dir_source",
    "default_cache_dir",
    "physics_description",
    "physics_key",
    "rule_file_name",
]
