"""The built-in scenarios: the package's own scenario files, found by name
from any install.

They ship inside the package (``drake_push/scenarios/``, package data in
the wheel), so a regular ``pip install .``, a wheel or an editable install
finds them the same way, from any folder. In a clone that folder is a link
to the repository's top-level ``scenarios/``, the one tree the README's
commands, the suite generator and recorded results name.

A name is a file's path under that folder without ``.yaml``:
``peg_in_hole``, ``changing/door_opens``, ``suite/clutter_dense__l``.

    >>> "changing/door_opens" in builtin_names()
    True
    >>> find_builtin("scenarios/peg_in_hole.yaml") == find_builtin("peg_in_hole")
    True
    >>> close_names("peg_in_hol")
    ['peg_in_hole', 'peg_in_hole_seated']
"""

from __future__ import annotations

import difflib
from pathlib import Path

#: The built-in scenario files (a link to the clone's ``scenarios/`` in a
#: source tree, a folder of package data in an install).
BUILTIN_DIR = Path(__file__).resolve().parent / "scenarios"
#: The generated evaluation suite's subfolder (``drake-push suite``).
SUITE = "suite"
_SUFFIXES = (".yaml", ".yml")


def builtin_names(folder: Path = BUILTIN_DIR, *, suite: bool = True) -> list[str]:
    """Every built-in scenario's name, sorted: the top folder's first, then
    each subfolder's (``changing/...``), the suite's last (left out when
    ``suite`` is false)."""
    if not folder.is_dir():
        return []
    names = [p.relative_to(folder).with_suffix("").as_posix() for p in folder.rglob("*.yaml")]
    names = [n for n in names if suite or not n.startswith(SUITE + "/")]
    return sorted(names, key=lambda n: (n.count("/"), n.startswith(SUITE + "/"), n))


def name_of(argument: str) -> str:
    """``argument`` as a built-in name: without a leading ``scenarios/``
    (the README's paths, typed in another folder) and without ``.yaml``."""
    name = argument.replace("\\", "/")
    if name.startswith("scenarios/"):
        name = name[len("scenarios/") :]
    for suffix in _SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def find_builtin(argument: str, folder: Path = BUILTIN_DIR) -> Path | None:
    """The built-in scenario file that ``argument`` names, or None."""
    name = name_of(argument)
    if not name or name.startswith("/") or ".." in name.split("/"):
        return None
    path = folder / f"{name}.yaml"
    try:
        return path if path.is_file() else None
    except (OSError, ValueError):  # a name the file system refuses
        return None


def find_builtin_folder(argument: str, folder: Path = BUILTIN_DIR) -> Path | None:
    """The built-in folder that ``argument`` names (``suite``,
    ``changing``, or ``scenarios/suite``), or None: ``drake-push bench
    suite`` runs the whole suite from any install."""
    name = name_of(argument).rstrip("/")
    if not name or name.startswith("/") or ".." in name.split("/"):
        return None
    path = folder / name
    return path if path.is_dir() else None


def close_names(argument: str, names: list[str] | None = None, count: int = 3) -> list[str]:
    """The built-in names most like ``argument`` (difflib's ratio, at least
    0.6), best first: a typo's "did you mean". The last part of a name is
    matched too, so ``door_opens`` finds ``changing/door_opens``."""
    names = builtin_names() if names is None else names
    wanted = name_of(argument)
    by_last = {n.rsplit("/", 1)[-1]: n for n in names if "/" in n}
    found = difflib.get_close_matches(wanted, names, n=count, cutoff=0.6)
    for last in difflib.get_close_matches(wanted, list(by_last), n=count, cutoff=0.8):
        if by_last[last] not in found:
            found.append(by_last[last])
    return found[:count]


def summary(path: Path, width: int = 72) -> str:
    """The first sentence of a scenario file's ``description``, cut to
    ``width`` characters (for ``drake-push scenarios``)."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
        text = " ".join(str(data.get("description", "") or "").split())
    except (OSError, yaml.YAMLError, AttributeError):
        return "(cannot be read)"
    sentence = text.split(". ")[0].rstrip(".")
    return sentence if len(sentence) <= width else sentence[: width - 3].rstrip() + "..."
