"""Meshcat playbacks of a sweep's episodes, replayed from their records.

    drake-push report RESULTS.jsonl --playbacks

An episode is a pure function of (scenario, controller, seed, settings), and
a context episode of the rule library it started with too. A record holds
all of it: the scenario file and its ``--set`` overrides are in its key, and
the library a context episode of a sweep started with is the one its chain's
previous episode ended with, kept in the sweep's ``libraries/`` folder
(:mod:`drake_push.evaluation.sweep`). :func:`replay` runs the episode again
with a Meshcat recording and writes it as a self-contained HTML file, then
compares the replay with the record (pushes, stop reason and final pose), so
a playback is known to show the episode that was measured, not a look-alike.
"""

from __future__ import annotations

import hashlib

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from drake_push.registry import CONTEXT_CONTROLLER

#: A replay matches its record when the final poses agree to this (m, rad):
#: the same code and seed give the same trajectory to the bit; this allows
#: only for a different build's floating-point order.
SAME_POSE = 1e-9


@dataclass(frozen=True)
class Playback:
    """What :func:`replay` made of one record.

    Attributes:
        episode: ``scenario__controller__seedN``.
        html: the playback written, or ``None`` when it could not be made.
        matches: the replay reproduced the record (pushes, stop reason and
            final pose within :data:`SAME_POSE`); ``None`` when not replayed.
        note: what differed, or why nothing was replayed; empty when it matched.
        failed: Drake failed (Meshcat could not start, the world could not
            be built): the playback asked for could not be made.
    """

    episode: str
    html: Path | None
    matches: bool | None
    note: str = ""
    failed: bool = False


#: The longest episode name (a file name is at most 255 bytes; the report
#: adds ``trail_`` and ``.png``).
MAX_EPISODE_NAME = 120


def episode_name(record: dict) -> str:
    """A file-name-safe name of an episode: ``scenario__controller__seedN``,
    each character that is not a letter, a digit, ``.``, ``_`` or ``-``
    replaced by ``_`` (a results line's scenario name is text: ``../x`` must
    not name a file outside the report's folder), and one longer than
    :data:`MAX_EPISODE_NAME` cut short, with a digest of the whole to keep
    names apart."""
    key = record["key"]
    name = f"{key['scenario']}__{key['controller']}__seed{key['seed']}"
    safe = "".join(c if (c.isascii() and c.isalnum()) or c in "._-" else "_" for c in name)
    if safe.startswith("."):
        safe = "_" + safe[1:]
    if safe == name and len(safe) <= MAX_EPISODE_NAME:
        return safe
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:12]
    return f"{safe[: MAX_EPISODE_NAME - 13]}-{digest}"


def chain_library_path(record: dict, results: Sequence[dict], results_dir: Path) -> Path | None:
    """The rule library a sweep's context episode started with: the one its
    chain's previous episode (same part and seed, ``order`` one less) ended
    with, in ``results_dir/libraries``. ``None`` for the chain's first
    episode (it started with no rules).

    Raises:
        FileNotFoundError: the previous episode, or its library file, is missing.
    """
    from drake_push.evaluation.sweep import LIBRARIES_FOLDER, key_digest

    chain = record.get("rule_library") or {}
    order = int(chain.get("order", 0))
    if order == 0:
        return None
    seed = record["key"]["seed"]
    previous = [
        r
        for r in results
        if r["key"]["controller"] == CONTEXT_CONTROLLER
        and r["key"]["seed"] == seed
        and (r.get("rule_library") or {}).get("part") == chain.get("part")
        and int((r.get("rule_library") or {}).get("order", -1)) == order - 1
    ]
    if not previous:
        raise FileNotFoundError(f"the chain's episode {order - 1} is not in the results")
    path = results_dir / LIBRARIES_FOLDER / f"{key_digest(previous[0]['key'])}.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the library the episode started with is missing")
    return path


def compare(record: dict, replayed: dict) -> str:
    """What differs between a record and its replay (empty when nothing does)."""
    differences = []
    for field in ("pushes", "stop_reason", "success"):
        if record.get(field) != replayed.get(field):
            differences.append(f"{field} {record.get(field)!r} -> {replayed.get(field)!r}")
    before, after = record.get("final_pose"), replayed.get("final_pose")
    if before is not None and after is not None:
        gap = max(abs(float(a) - float(b)) for a, b in zip(before, after, strict=True))
        if not gap <= SAME_POSE:
            differences.append(f"final pose off by {gap:.3g}")
    return "; ".join(differences)


def replay(
    record: dict,
    results: Sequence[dict],
    results_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    scenario_file: Path,
    progress: Callable[[str], None] | None = None,
) -> Playback:
    """Runs ``record``'s episode again, recording it into
    ``out_dir/<episode>.html``, and compares the replay with the record.

    Args:
        record: one results record (``drake-push bench``).
        results: every record of the results file (a context episode's chain).
        results_dir: the sweep's folder (its ``libraries/``).
        out_dir: where the HTML goes (made if missing).
        scenario_file: the record's scenario file, found by the caller.
        progress: called with a line before the episode runs.
    """
    from drake_push.control.context import RuleLibrary
    from drake_push.scenario import load_scenario
    from drake_push.sim.episode import run_episode

    key = record["key"]
    name = episode_name(record)
    library = None
    if key["controller"] == CONTEXT_CONTROLLER:
        try:
            path = chain_library_path(record, results, Path(results_dir))
        except FileNotFoundError as error:
            return Playback(name, None, None, f"not replayed: {error}")
        library = RuleLibrary.load(path) if path is not None else None
    scenario = load_scenario(scenario_file, list(key.get("overrides") or ()))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    html = out / f"{name}.html"
    if progress is not None:
        progress(f"replaying {name} into {html}")
    try:
        result = run_episode(scenario, key["controller"], key["seed"], html=html, library=library)
    except RuntimeError as error:  # Meshcat could not start, Drake refused the world
        message = " ".join(str(error).split())[:300] or type(error).__name__
        return Playback(name, None, None, f"Not replayed: Drake failed: {message}", failed=True)
    difference = compare(record, result.to_dict())
    return Playback(name, html, not difference, difference)


def describe(playback: Playback, relative_to: Path) -> str:
    """One line for the report: the link and whether it is the measured episode."""
    if playback.html is None:
        return playback.note
    link = os.path.relpath(playback.html, relative_to)
    if playback.matches:
        return f"[Meshcat playback]({link}) (replayed: the recorded episode, pushes and final pose)"
    return f"[Meshcat playback]({link}) (replayed, but it differs from the record: {playback.note})"


__all__ = [
    "SAME_POSE",
    "Playback",
    "chain_library_path",
    "compare",
    "describe",
    "episode_name",
    "replay",
]
