"""Local context: one controller per sensed context, and the library of rules.

The paper's switching controller keeps a controller per *local context*,
the occupancy of the configuration-space cells around the part's sensed
cell, because contact with obstacles changes what a push does: a push into a
wall barely moves the part, a push along it makes it slide, a push near an
edge turns it about the edge. Here a rule is a forward table (action ->
predicted displacement, with its spread over trials) learnt for one context,
and the controller of that context is the learned controller inverting that
table (:class:`~drake_push.control.controllers.LearnedController`), exactly
as in free space. The all-free context uses the free-space table.

* :func:`local_context` reads a context off a C-space grid (orthogonal,
  ``deep`` or ``full`` neighbourhoods), :func:`context_code` packs its bits,
  :func:`describe_context` names them.
* :class:`ContextKey` names a rule: the part (a signature of its polygon and
  the contact settings, so a library can hold rules for several parts), the
  neighbourhood the context was read with, the context code and, optionally,
  a sector of the part's orientation (a table is in the part's frame, while a
  context's bits are world directions: with more than one sector, the same
  code at very different orientations gets separate rules).
* :class:`RuleLibrary` is an immutable map from keys to
  :class:`ContextRule`: ``find_control(key)`` looks a rule up, ``with_rule``
  returns the library with one more. It saves to, and loads from, one
  ``.npz`` file, so rules learnt on one task serve the next.
* :class:`ContextController` turns a rule into a push, and says when no
  action of the rule is predicted to make progress (a predicted trap).
* :meth:`ContextRule.refined` (and :meth:`RuleLibrary.refined`) moves the
  row of the push a rule chose towards the displacement that push was
  observed to make, a running mean with the rule's trials counting as
  prior observations; :func:`prediction_error` and :func:`learning_curve`
  measure how far a row's prediction is from what a push did.

Rules are learnt by trials in the simulated world
(:mod:`drake_push.sim.trials`); this module is pure numpy and imports no
pydrake.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from drake_push.control.actions import Action, ActionSet, ForwardTable
from drake_push.control.controllers import LearnedController, predicted_outcomes, wanted_motion
from drake_push.files import write_atomically
from drake_push.planning.cspace import CSpace, Grid, build_cspace, make_grid
from drake_push.planning.types import Segment
from drake_push.polygon import Polygon
from drake_push.registry import FULL_NEIGHBOURS, NEIGHBOURHOODS, ORTHOGONAL_NEIGHBOURS
from drake_push.scenario import Scenario


def local_context(
    free: np.ndarray, grid: Grid, pose: np.ndarray, neighbours: np.ndarray = ORTHOGONAL_NEIGHBOURS
) -> np.ndarray:
    """Occupancy of the cells at ``neighbours`` offsets from ``pose``'s cell.

    Args:
        free: ``(nx, ny, ntheta)`` C-space free cells.
        grid: its grid (theta wraps round).
        pose: ``(x, y, theta)``.
        neighbours: ``(K, 3)`` integer cell offsets.

    Returns:
        ``(K,)`` 0/1 floats, 1 where the neighbour is blocked or off the table.
    """
    # Rounded as Grid.cell_of rounds (floor(x + 1/2)), so that the context
    # is that of the cell the planner and the monitor see.
    i = np.floor((pose[0] - grid.x0) / grid.cell_size + 0.5)
    j = np.floor((pose[1] - grid.y0) / grid.cell_size + 0.5)
    k = np.floor((pose[2] - grid.theta0) / grid.dtheta + 0.5)
    cell = np.array([i, j, k], dtype=np.int64) + neighbours
    nx, ny, nk = free.shape
    inside = (cell[:, 0] >= 0) & (cell[:, 0] < nx) & (cell[:, 1] >= 0) & (cell[:, 1] < ny)
    blocked = np.ones(len(cell))
    c = cell[inside]
    blocked[inside] = ~free[c[:, 0], c[:, 1], c[:, 2] % nk]
    return blocked


def context_code(bits: np.ndarray) -> int:
    """The context as an integer: bit ``b`` set when neighbour ``b`` is blocked."""
    return int(sum(1 << b for b, v in enumerate(bits) if v > 0.5))


_AXES = ("x", "y", "theta")


def describe_context(code: int, neighbours: np.ndarray = ORTHOGONAL_NEIGHBOURS) -> str:
    """The blocked neighbours of a context code, by name (``"free"`` for 0).

    >>> describe_context(0), describe_context(0b000101), describe_context(0b110000)
    ('free', '+x +y', '+theta -theta')
    >>> describe_context(1 << 6, NEIGHBOURHOODS["deep"])
    '+2x'
    """
    if code == 0:
        return "free"
    names = []
    for bit, offset in enumerate(np.asarray(neighbours)):
        if code >> bit & 1:
            parts = [("+" if v > 0 else "-") + (f"{abs(v)}" if abs(v) > 1 else "") + axis
                     for v, axis in zip(offset, _AXES) if v != 0]  # fmt: skip
            names.append("".join(parts))
    return " ".join(names)


#: File format of a saved library (the ``format`` field of its header).
LIBRARY_FORMAT = "drake_push.rules/1"
#: The all-free context's code: it uses the free-space table.
FREE_CONTEXT = 0
#: A predicted trap: no action of the rule, at any length, is predicted to
#: remove this fraction of the wanted motion (weighted squared norm; see
#: :func:`progress_gain`).
TRAP_GAIN = 0.05


def part_signature(polygon: Polygon, mu_contact: float, pusher_radius: float) -> str:
    """A short name for a part and its contact settings: rules learnt for
    one part are not used for another.

    >>> from drake_push.shapes import shape
    >>> len(part_signature(shape("L"), 0.3, 0.005))
    12
    """
    data = np.round(np.asarray(polygon.vertices, dtype=np.float64), 9).tobytes()
    data += np.round([mu_contact, pusher_radius], 9).tobytes()
    return hashlib.sha256(data).hexdigest()[:12]


def orientation_sector(theta: float, sectors: int) -> int:
    """Which of ``sectors`` equal sectors of the turn ``theta`` lies in (the
    first is centred on 0).

    >>> orientation_sector(0.1, 4), orientation_sector(np.pi, 4), orientation_sector(-0.1, 1)
    (0, 2, 0)
    """
    if sectors <= 1:
        return 0
    width = 2 * np.pi / sectors
    return int(np.floor(np.mod(theta + width / 2, 2 * np.pi) / width)) % sectors


@dataclass(frozen=True, order=True)
class ContextKey:
    """What a rule is for.

    Attributes:
        part: :func:`part_signature` of the part.
        neighbourhood: the neighbourhood's name (``orthogonal``, ...).
        code: the context code (bit ``b`` set when neighbour ``b`` is blocked).
        sector: the orientation sector (0 when there is one).
    """

    part: str
    neighbourhood: str
    code: int
    sector: int = 0

    def __str__(self) -> str:
        return f"{self.code}" if self.sector == 0 else f"{self.code}/{self.sector}"

    @property
    def stream_word(self) -> int:
        """The context as one integer, ``code * 64 + sector``: the last word
        of the random stream of its rule's trials
        (``drake_push.streams.Stream.TRIAL_DIRECTION``), so each context's
        trials draw their own direction errors. Distinct for distinct keys
        of a neighbourhood while there are at most 64 sectors.

        >>> ContextKey("part", "orthogonal", 5, 2).stream_word
        322
        """
        return self.code * 64 + self.sector


@dataclass(frozen=True)
class ContextRule:
    """A forward table learnt for one context.

    Attributes:
        key: the context.
        table: the actions available there and their trial outcomes (may be
            empty: no push can be made there).
        pose: where the trials were made (world frame).
        scenario: the task it was learnt on.
        trials: pushes tried.
        learn_time_s: wall time of the trials.
        relearnt: how many times the context's rule has been learnt again
            (:class:`Relearning`): this rule replaced one of ``relearnt - 1``.
        refinements: per action (row of ``table``), how many observed pushes
            have refined its samples (:meth:`refined`); a tuple of ``A``
            integers >= 0. Left empty, it is all zeros (a rule as learnt).

    Raises:
        ValueError: ``refinements`` is not one integer >= 0 per action.
    """

    key: ContextKey
    table: ForwardTable
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scenario: str = ""
    trials: int = 0
    learn_time_s: float = 0.0
    relearnt: int = 0
    refinements: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        counts = self.refinements
        if self.table is not None and len(counts) == 0:
            counts = (0,) * len(self.table.actions)
        counts = np.asarray(counts)
        actions = None if self.table is None else len(self.table.actions)
        if counts.ndim != 1 or (actions is not None and len(counts) != actions):
            raise ValueError(f"rule of context {self.key}: refinements: shape {counts.shape}, "
                             f"expected ({actions},) (one count per action)")  # fmt: skip
        if len(counts) and (counts.dtype.kind not in "iu" or (counts < 0).any()):
            raise ValueError(f"rule of context {self.key}: refinements: {counts.tolist()!r:.60}, "
                             "expected integers >= 0")  # fmt: skip
        # A tuple of ints: compared by value and hashable, as a frozen field should be.
        object.__setattr__(self, "refinements", tuple(int(c) for c in counts))

    def __deepcopy__(self, memo: dict):
        return self  # immutable

    @property
    def refined_pushes(self) -> int:
        """Observed pushes that have refined this rule, over all its actions."""
        return sum(self.refinements)

    def refined(self, action: int, observed, scale: float = 1.0) -> ContextRule:
        """This rule with row ``action`` of its table moved towards an
        observed push (a new rule; this one is unchanged).

        The update is a running mean in which the row's ``S`` trial samples
        count as ``S`` prior observations. The push was ``scale`` times as
        long as the row's (the learned controller shortens pushes); as the
        controller assumes (quasi-static motion is, to first order,
        proportional to the push length), it stands for the full-length
        displacement ``y = observed / scale``. With the row's mean ``m``
        (:attr:`ForwardTable.mean`) and ``n`` its count of refinements so
        far, every one of its samples moves by the same

            ``(y - m) / (S + n + 1)``,

        so the mean becomes ``m + (y - m) / (S + n + 1)`` and the count
        ``n + 1``. After pushes ``y_1 .. y_n`` the row's mean is therefore

            ``m_n = (S m_0 + y_1 + ... + y_n) / (S + n)``,

        the mean of the trials and the observations, each weighing one: it
        tends to the observations' mean as pushes accumulate, and for a
        constant ``y`` its error ``|m_n - y| = S |m_0 - y| / (S + n)``
        falls with every push. The spread of the samples about their mean
        (:attr:`ForwardTable.spread`, which the controller penalises) is
        left as the trials found it: it is the spread over the unknown
        pressure distribution at the trial pose, which single pushes at
        varying estimates do not measure (their scatter holds the
        estimate's error too), and with ``S = 1`` there is no spread to
        rescale. The other rows, and ``trials``, are unchanged; the update
        is deterministic.

        Args:
            action: the row (index into ``table.actions``) of the push made.
            observed: ``(dx, dy, dtheta)``, the part's displacement over the
                push in the part frame at the push's start (the frame of
                the table's samples); ``dtheta`` in radians, unwrapped.
            scale: the push's length over the row's push length (> 0).

        Returns:
            The refined rule, its ``refinements[action]`` one higher.

        Raises:
            ValueError: ``action`` is not a row of the table, ``observed``
                is not 3 finite numbers, or ``scale`` is not finite and > 0
                (the message names which).
        """
        where = f"refining the rule of context {self.key}"
        if self.table is None:
            raise ValueError(f"{where}: the rule has no table")
        row, full = _observed_push(self.table, action, observed, scale, where)
        samples = np.array(self.table.samples, dtype=np.float64)  # a copy: this rule keeps its own
        seen = self.refinements[row]
        mean = samples[row].mean(axis=0)
        with np.errstate(over="ignore", invalid="ignore"):
            samples[row] += (full - mean) / (samples.shape[1] + seen + 1)
        if not np.isfinite(samples[row]).all():
            raise ValueError(f"{where}: observed / scale = {full.tolist()} moves action {row}'s "
                             "samples out of the finite numbers")  # fmt: skip
        t = self.table
        counts = list(self.refinements)
        counts[row] += 1
        return replace(self, table=ForwardTable(t.actions, samples, t.mu_contact, t.pusher_radius),
                       refinements=tuple(counts))  # fmt: skip


def _observed_push(table: ForwardTable, action, observed, scale, where: str):
    """``(row, observed / scale)`` of an observed push, checked against ``table``."""
    count = len(table.actions)
    if not (isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_))
            and 0 <= action < count):  # fmt: skip
        rows = f"an integer in [0, {count - 1}]" if count else "none: the table has no actions"
        raise ValueError(f"{where}: action: {_kind(action)}, expected {rows}")
    try:
        push = np.asarray(observed, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: observed: {_kind(observed)}, expected (dx, dy, dtheta), "
                         "3 finite numbers") from None  # fmt: skip
    if push.shape != (3,) or not np.isfinite(push).all():
        raise ValueError(f"{where}: observed: {push.tolist()!r:.60} (shape {push.shape}), "
                         "expected (dx, dy, dtheta), 3 finite numbers")  # fmt: skip
    if not (_is_number(scale) or isinstance(scale, np.floating)) or not (
        np.isfinite(scale) and scale > 0
    ):
        raise ValueError(f"{where}: scale: {_kind(scale)}, expected a finite number > 0 "
                         "(the push's length over the row's)")  # fmt: skip
    with np.errstate(over="ignore"):
        full = push / float(scale)
    if not np.isfinite(full).all():
        raise ValueError(f"{where}: observed / scale = {full.tolist()} is not finite")
    return int(action), full


def prediction_error(rule_or_table: ContextRule | ForwardTable, action: int, observed,
                     scale: float = 1.0, *, rotation_weight: float) -> float:  # fmt: skip
    """How far row ``action``'s prediction was from an observed push, in
    the planner's metric (:meth:`~drake_push.planning.types.Segment.length`,
    as the monitor measures how far a part moved): with the residual
    ``e = observed - scale * m`` (``m`` the row's mean; a push ``scale`` as
    long is predicted to move the part ``scale * m``, as the learned
    controller assumes),

        ``error = hypot(e_x, e_y) + rotation_weight * |e_theta|``  (metres).

    A learning curve plots this, push by push, before each push refines
    the row (:func:`learning_curve`).

    Args:
        rule_or_table: a rule, or a forward table.
        action: the row of the push made.
        observed: ``(dx, dy, dtheta)`` it made, in the part frame at its start.
        scale: its length over the row's push length (> 0).
        rotation_weight: metres per radian (the scenario's
            :meth:`~drake_push.scenario.Scenario.rotation_weight`).

    Raises:
        ValueError: as :meth:`ContextRule.refined`, or ``rotation_weight``
            is not finite and >= 0.

    >>> from drake_push.control.actions import ActionSet
    >>> actions = ActionSet(np.zeros((1, 2)), np.array([[0.02, 0.0]]), np.zeros(1, int), np.zeros(1))
    >>> table = ForwardTable(actions, np.array([[[0.01, 0.0, 0.1], [0.01, 0.0, 0.3]]]), 0.3, 0.005)
    >>> round(prediction_error(table, 0, [0.005, 0.0, 0.0], 0.5, rotation_weight=0.05), 6)
    0.005
    """
    table = rule_or_table.table if isinstance(rule_or_table, ContextRule) else rule_or_table
    where = "prediction error"
    if table is None:
        raise ValueError(f"{where}: the rule has no table")
    if not (_is_number(rotation_weight) or isinstance(rotation_weight, np.floating)) or not (
        np.isfinite(rotation_weight) and rotation_weight >= 0
    ):
        raise ValueError(f"{where}: rotation_weight: {_kind(rotation_weight)}, "
                         "expected a finite number >= 0 (m/rad)")  # fmt: skip
    row, full = _observed_push(table, action, observed, scale, where)
    residual = float(scale) * (full - table.samples[row].mean(axis=0))
    return Segment((0.0, 0.0, 0.0), tuple(map(float, residual))).length(float(rotation_weight))


def learning_curve(rule: ContextRule, pushes, *, rotation_weight: float
                   ) -> tuple[np.ndarray, ContextRule]:  # fmt: skip
    """A rule's prediction error against the pushes it has seen: each push
    is predicted by the rule as refined by the pushes before it, then
    refines it.

    Args:
        rule: the rule before the pushes.
        pushes: ``(action, observed, scale)`` triples, in the order made
            (as :meth:`ContextRule.refined` takes them).
        rotation_weight: metres per radian (:func:`prediction_error`).

    Returns:
        ``(errors (N,), rule)``: error ``k`` is push ``k``'s
        :func:`prediction_error` by the rule refined by pushes ``0 .. k - 1``,
        and the rule refined by all of them.
    """
    errors = []
    for action, observed, scale in pushes:
        errors.append(prediction_error(rule, action, observed, scale,
                                       rotation_weight=rotation_weight))  # fmt: skip
        rule = rule.refined(action, observed, scale)
    return np.array(errors, dtype=np.float64), rule


def _evidence(rule: ContextRule) -> tuple[int, int, int]:
    """What :meth:`RuleLibrary.merged_keeping_tried` ranks rules of one key by."""
    return (rule.relearnt, rule.trials, rule.refined_pushes)


@dataclass(frozen=True)
class RuleLibrary:
    """Context rules by key (immutable: :meth:`with_rule` makes a new one).

    >>> RuleLibrary().find_control(ContextKey("p", "orthogonal", 5)) is None
    True
    """

    rules: tuple[ContextRule, ...] = ()
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index = {}
        for rule in self.rules:
            if rule.key in index:
                raise ValueError(f"two rules for context {rule.key}")
            index[rule.key] = rule
        object.__setattr__(self, "_index", index)

    def __deepcopy__(self, memo: dict):
        return self  # immutable; Drake copies abstract state on every update

    def __len__(self) -> int:
        return len(self.rules)

    def __contains__(self, key: ContextKey) -> bool:
        return key in self._index

    def find_control(self, key: ContextKey) -> ContextRule | None:
        """The rule for ``key``, or ``None`` when it has to be learnt."""
        return self._index.get(key)

    def with_rule(self, rule: ContextRule) -> RuleLibrary:
        """This library with ``rule`` added (replacing one for the same key)."""
        return RuleLibrary(tuple(r for r in self.rules if r.key != rule.key) + (rule,))

    def refined(self, key: ContextKey, action: int, observed, scale: float = 1.0) -> RuleLibrary:
        """This library with ``key``'s rule refined by an observed push
        (:meth:`ContextRule.refined`, which states the update), in its place.

        Raises:
            KeyError: the library has no rule for ``key`` (the free context
                has none: its table is the free-space controller's).
            ValueError: as :meth:`ContextRule.refined`.
        """
        rule = self._index.get(key)
        if rule is None:
            raise KeyError(f"no rule for context {key} to refine")
        new = rule.refined(action, observed, scale)
        return RuleLibrary(tuple(new if r.key == key else r for r in self.rules))

    def merged(self, other: RuleLibrary) -> RuleLibrary:
        """Rules of both; for a key in both, ``other``'s, whatever either's
        ``relearnt``, ``trials`` or refinements (an overlay; saves merge
        with :meth:`merged_keeping_tried`)."""
        library = self
        for rule in other.rules:
            library = library.with_rule(rule)
        return library

    def for_part(self, part: str) -> tuple[ContextRule, ...]:
        return tuple(r for r in self.rules if r.key.part == part)

    def merged_keeping_tried(self, other: RuleLibrary) -> RuleLibrary:
        """Rules of both; for a key in both, the rule learnt again more
        often (:attr:`ContextRule.relearnt`: a rule that replaced a failing
        one is never undone by the one it replaced), then the one with more
        trials, then the one refined by more observed pushes
        (:attr:`ContextRule.refined_pushes`: a rule refined in a run wins
        over the same rule as it was loaded), and on a tie this library's:
        merging is deterministic and a rule learnt with more evidence is
        never replaced by one with less. Trials come before refinements: a
        rule's trials say how it was learnt (every action, at its trial
        pose), its refinements how it has been used since (the rows a
        controller chose); between two learnings the larger one wins, and
        refinements decide between copies of one learning.

        >>> a = ContextRule(ContextKey("p", "orthogonal", 1), None, trials=4)
        >>> b = ContextRule(ContextKey("p", "orthogonal", 1), None, trials=4, scenario="b")
        >>> RuleLibrary((a,)).merged_keeping_tried(RuleLibrary((b,))).rules[0].scenario
        ''
        >>> c = ContextRule(ContextKey("p", "orthogonal", 1), None, trials=4, scenario="c",
        ...                 refinements=(0, 1))
        >>> RuleLibrary((a,)).merged_keeping_tried(RuleLibrary((c,))).rules[0].scenario
        'c'
        """
        rules = {rule.key: rule for rule in self.rules}  # in order, this library's first
        for rule in other.rules:
            mine = rules.get(rule.key)
            if mine is None or _evidence(rule) > _evidence(mine):
                rules[rule.key] = rule  # a replaced rule keeps its place
        return RuleLibrary(tuple(rules.values()))

    def save(self, path: str | os.PathLike, *, merge: bool = True) -> None:
        """Writes the library to one ``.npz`` file (whole or not at all).

        With ``merge`` (the default), runs sharing one file keep each other's
        rules: under an exclusive lock on the sibling file ``PATH.lock``
        (``fcntl.flock``; the lock file is left in place, as removing it
        would race with a waiting writer), the file is read again and its
        rules are merged with these (:meth:`merged_keeping_tried`, the
        file's rules first), then the result is written. Without ``merge``
        the file is replaced (the rule cache's one-rule files, where the
        last write wins).

        Raises:
            RuleFileError: ``merge`` and the file there is not a valid rule
                library (it is left as it is, not overwritten).
            OSError: the file or its lock cannot be written.
        """
        path = Path(path)
        if not merge:
            self._write(path)
            return
        with open(path.with_name(path.name + ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            library = self
            if path.exists():
                library = RuleLibrary.load(path).merged_keeping_tried(self)
            library._write(path)

    def _write(self, path: Path) -> None:
        arrays: dict[str, np.ndarray] = {}
        header = {"format": LIBRARY_FORMAT, "version": LIBRARY_VERSION, "rules": []}
        for i, rule in enumerate(self.rules):
            t = rule.table
            arrays.update({
                f"r{i}_points": t.actions.points, f"r{i}_vectors": t.actions.vectors,
                f"r{i}_edges": t.actions.edges, f"r{i}_angles": t.actions.angles,
                f"r{i}_samples": t.samples,
            })  # fmt: skip
            header["rules"].append({
                "part": rule.key.part, "neighbourhood": rule.key.neighbourhood,
                "code": int(rule.key.code), "sector": int(rule.key.sector),
                "pose": list(map(float, rule.pose)), "scenario": rule.scenario,
                "trials": int(rule.trials), "learn_time_s": float(rule.learn_time_s),
                "relearnt": int(rule.relearnt), "refinements": list(map(int, rule.refinements)),
                "mu_contact": t.mu_contact, "pusher_radius": t.pusher_radius,
            })  # fmt: skip
        arrays["header"] = np.array(json.dumps(header))

        def write(target: str) -> None:
            with open(target, "wb") as handle:
                np.savez_compressed(handle, **arrays)
            # Read back before it replaces the file: a rule that load would
            # refuse (NaN from a failed trial, say) never makes the whole
            # library unreadable; the old file stays as it was.
            try:
                RuleLibrary.load(target)
            except RuleFileError as error:
                raise RuleFileError(path, f"not written: {error.what}") from None

        write_atomically(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> RuleLibrary:
        """Reads a library written by :meth:`save`, checking all of it: the
        archive, the header (a JSON object of the right format and version,
        every field of every rule of its type and range), and every array
        (present, of its dtype and of the shape its rule's action set
        implies, all finite). Files of version 1 (no ``version`` field)
        load as before; so do files written before rules were refined (no
        ``refinements`` field): their rules' counts are all zeros.

        Raises:
            RuleFileError: the file cannot be read or is not a valid rule
                library (one line naming the file and the fault).
        """
        path = Path(path)
        try:
            with zipfile.ZipFile(path) as archive:
                return _read_library(path, archive)
        except RuleFileError:
            raise
        except FileNotFoundError:
            raise RuleFileError(path, "no such file") from None
        except IsADirectoryError:
            raise RuleFileError(path, "is a folder, not a rule library") from None
        except OSError as error:
            raise RuleFileError(path, f"cannot be read: {error.strerror or error}") from None
        except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OverflowError,
                NotImplementedError, RuntimeError) as error:  # fmt: skip
            # zipfile's faults: damaged data, sizes, unsupported or encrypted members.
            what = "empty file" if _is_empty(path) else f"damaged or truncated archive ({error})"
            raise RuleFileError(path, f"not a rule library: {what}") from None


class RuleFileError(ValueError):
    """A rule library file that cannot be read or is not valid.

    Its message is one line, ``PATH: what is wrong``.

    Attributes:
        path: the file.
        what: what is wrong with it.
    """

    def __init__(self, path: str | os.PathLike, what: str):
        self.path = Path(path)
        self.what = " ".join(str(what).split())  # one line, whatever the cause said
        super().__init__(f"{self.path}: {self.what}")


#: Version of the library file layout (the ``version`` field of its header;
#: files without it are version 1, the same layout). A rule's
#: ``refinements`` field (:attr:`ContextRule.refinements`, a list of one
#: count per action) is optional and left the version as it was: a reader
#: that predates it loads such a file, refined samples included, and only
#: the counts go unread, whereas a new version would make it refuse every
#: file written from now on. (The counts are in the header, not an array of
#: their own, because an optional array whose name is damaged would go
#: missing unnoticed; the header is one checked member.)
LIBRARY_VERSION = 2
#: Bound on a library's arrays, uncompressed, checked before reading them
#: (a file's own sizes are not trusted with the machine's memory).
MAX_LIBRARY_BYTES = 1 << 30


def _is_empty(path: Path) -> bool:
    try:
        return path.stat().st_size == 0
    except OSError:
        return False


def _read_library(path: Path, archive: zipfile.ZipFile) -> RuleLibrary:
    """The library in an open archive, validated (see :meth:`RuleLibrary.load`)."""

    def fail(what: str) -> RuleFileError:
        return RuleFileError(path, what)

    members = {info.filename: info for info in archive.infolist()}
    total = sum(info.file_size for info in members.values())
    if total > MAX_LIBRARY_BYTES:
        raise fail(f"{total} bytes of arrays, more than the {MAX_LIBRARY_BYTES} a library may hold")

    def array(name: str) -> np.ndarray:
        info = members.get(f"{name}.npy")
        if info is None:
            raise fail(f"not a rule library: no array {name!r}")
        with archive.open(info) as stream:
            try:
                version = np.lib.format.read_magic(stream)
                read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                               (2, 0): np.lib.format.read_array_header_2_0}.get(version)  # fmt: skip
                if read_header is None:
                    raise ValueError(f".npy format version {version} is not read here")
                shape, _, dtype = read_header(stream)
                declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
                if dtype.hasobject or declared > info.file_size:
                    raise ValueError(f"its header declares {shape} {dtype}, not its data")
            except ValueError as error:
                raise fail(f"array {name!r}: {error}") from None
        with archive.open(info) as stream:
            try:
                return np.lib.format.read_array(stream, allow_pickle=False)
            except ValueError as error:
                raise fail(f"array {name!r}: {error}") from None

    header_array = array("header")
    if header_array.shape != () or header_array.dtype.kind != "U":
        raise fail("not a rule library: its header is not one string")
    try:
        header = json.loads(str(header_array))
    except ValueError as error:
        raise fail(f"not a rule library: its header is not JSON ({error})") from None
    if not isinstance(header, dict):
        kind = {list: "list", str: "string", bool: "boolean", type(None): "null"}.get(
            type(header), "number"
        )
        raise fail(f"not a rule library: its header is a JSON {kind}, not an object")
    if header.get("format") != LIBRARY_FORMAT:
        raise fail(f"not a rule library: format {header.get('format')!r}, not {LIBRARY_FORMAT!r}")
    version = header.get("version", 1)
    if not _is_int(version) or version < 1:
        raise fail(f"header: version: {version!r} is not a version number")
    if version > LIBRARY_VERSION:
        raise fail(f"header: version {version} is newer than this drake_push reads "
                   f"({LIBRARY_VERSION}): update drake_push")  # fmt: skip
    metas = header.get("rules")
    if not isinstance(metas, list):
        raise fail(f"header: rules: {_kind(metas)}, expected a list")
    rules = []
    for i, meta in enumerate(metas):
        rules.append(_read_rule(i, meta, array, fail))
    try:
        return RuleLibrary(tuple(rules))
    except ValueError as error:
        raise fail(f"header: {error}") from None


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _kind(value) -> str:
    return "missing" if value is None else f"{value!r:.40} ({type(value).__name__})"


def _read_rule(i: int, meta, array, fail) -> ContextRule:
    """Rule ``i`` of a library: its header entry ``meta`` and its arrays."""
    where = f"rule {i}"
    if not isinstance(meta, dict):
        raise fail(f"{where}: {_kind(meta)}, expected a JSON object")

    def field_of(name: str, check, expected: str):
        value = meta.get(name)
        if not check(value):
            raise fail(f"{where}: {name}: {_kind(value)}, expected {expected}")
        return value

    def finite(low: float, strict: bool = False):
        return lambda v: _is_number(v) and np.isfinite(v) and (v > low if strict else v >= low)

    part = field_of("part", lambda v: isinstance(v, str) and v != "", "a part signature")
    neighbourhood = field_of("neighbourhood", lambda v: v in NEIGHBOURHOODS,
                             f"one of {', '.join(NEIGHBOURHOODS)}")  # fmt: skip
    bits = len(NEIGHBOURHOODS[neighbourhood])
    code = field_of("code", lambda v: _is_int(v) and 0 <= v < 1 << bits,
                    f"an integer in [0, {(1 << bits) - 1}] ({bits} neighbours)")  # fmt: skip
    sector = field_of("sector", lambda v: _is_int(v) and v >= 0, "an integer >= 0")
    where = f"rule {i} (context {ContextKey(part, neighbourhood, code, sector)})"
    pose = field_of(
        "pose", lambda v: isinstance(v, list) and len(v) == 3 and all(map(finite(-np.inf), v)),
        "3 finite numbers (x, y, theta)",
    )  # fmt: skip
    scenario = field_of("scenario", lambda v: isinstance(v, str), "a string")
    trials = field_of("trials", lambda v: _is_int(v) and v >= 0, "an integer >= 0")
    learn_time_s = field_of("learn_time_s", finite(0.0), "a finite number >= 0")
    # Absent in files written before rules could be learnt again: 0.
    relearnt = meta.get("relearnt", 0)
    if not (_is_int(relearnt) and relearnt >= 0):
        raise fail(f"{where}: relearnt: {_kind(relearnt)}, expected an integer >= 0")
    mu_contact = field_of("mu_contact", finite(0.0), "a finite number >= 0")
    pusher_radius = field_of("pusher_radius", finite(0.0, strict=True), "a finite number > 0")

    arrays = {}
    for name, kinds in (("points", "f"), ("vectors", "f"), ("edges", "iu"), ("angles", "f"),
                        ("samples", "f")):  # fmt: skip
        a = array(f"r{i}_{name}")
        if a.dtype.kind not in kinds:
            expected = "integers" if kinds == "iu" else "floats"
            raise fail(f"{where}: r{i}_{name}: dtype {a.dtype}, expected {expected}")
        if kinds == "f" and not np.isfinite(a).all():
            raise fail(f"{where}: r{i}_{name}: holds NaN or infinite values")
        arrays[name] = a
    n = len(arrays["points"]) if arrays["points"].ndim else -1
    expected_shapes = {
        "points": ((n, 2), f"({n}, 2)"), "vectors": ((n, 2), f"({n}, 2)"),
        "edges": ((n,), f"({n},)"), "angles": ((n,), f"({n},)"),
    }  # fmt: skip
    for name, (shape, text) in expected_shapes.items():
        if arrays[name].shape != shape or n < 0:
            raise fail(f"{where}: r{i}_{name}: shape {arrays[name].shape}, expected {text} "
                       f"(one row per action)")  # fmt: skip
    samples = arrays["samples"]
    if (
        samples.ndim != 3
        or samples.shape[0] != n
        or samples.shape[2] != 3
        or (n > 0 and samples.shape[1] < 1)
    ):
        raise fail(f"{where}: r{i}_samples: shape {samples.shape}, expected ({n}, S, 3) with "
                   "S >= 1 (one row per action, one (dx, dy, dtheta) per sample)")  # fmt: skip
    if (arrays["edges"] < 0).any():
        raise fail(f"{where}: r{i}_edges: negative edge index")
    # Absent in files written before rules were refined by pushes: zeros.
    refinements = meta.get("refinements", [0] * n)
    if not (isinstance(refinements, list) and len(refinements) == n
            and all(_is_int(c) and 0 <= c < 1 << 63 for c in refinements)):  # fmt: skip
        raise fail(f"{where}: refinements: {_kind(refinements)}, expected a list of {n} "
                   "integers >= 0 (pushes that refined each action)")  # fmt: skip
    if n and not (np.linalg.norm(arrays["vectors"], axis=1) > 0).all():
        raise fail(f"{where}: r{i}_vectors: a push of length 0")
    table = ForwardTable(
        ActionSet(arrays["points"], arrays["vectors"], arrays["edges"], arrays["angles"]),
        samples, float(mu_contact), float(pusher_radius),
    )  # fmt: skip
    return ContextRule(
        ContextKey(part, neighbourhood, code, sector), table, tuple(map(float, pose)), scenario,
        trials, float(learn_time_s), int(relearnt), tuple(refinements),
    )  # fmt: skip


def subset_table(table: ForwardTable, keep: np.ndarray) -> ForwardTable:
    """The table restricted to the actions where ``keep`` is true."""
    keep = np.asarray(keep, dtype=bool)
    a = table.actions
    actions = ActionSet(a.points[keep], a.vectors[keep], a.edges[keep], a.angles[keep])
    return ForwardTable(actions, table.samples[keep], table.mu_contact, table.pusher_radius)


@dataclass(frozen=True)
class ContextDecision:
    """A context controller's push and why.

    Attributes:
        action: the push (when the rule has no available action, the
            free-space controller's, flagged as a predicted trap).
        key: the rule used.
        predicted_trap: no action of the rule is predicted to make progress.
        gain: :func:`progress_gain`: the largest fraction of the wanted
            motion any available push is predicted to remove (1: all of it;
            0: none).
        row: the row of the rule's table that chose the push (``-1``: the
            free-space table chose it, in the free context or for a rule
            with no action).
        scale: the scale of that row's push.
        outcomes: that row's displacement samples for the push as made
            (:func:`~drake_push.control.controllers.predicted_outcomes`).
    """

    action: Action
    key: ContextKey
    predicted_trap: bool
    gain: float
    row: int = -1
    outcomes: tuple = ()
    scale: float = 1.0


@dataclass(frozen=True)
class ContextController:
    """The learned controller, with each context's own table.

    Args:
        free: the free-space learned controller (its table serves the
            all-free context; its distance function, weights and step serve
            every rule).
        part: :func:`part_signature` of the part.
        neighbourhood: name of the neighbourhood the codes come from.
        sectors: orientation sectors per turn (1: a rule per code, as in
            the paper).
    """

    free: LearnedController
    part: str
    neighbourhood: str = "orthogonal"
    sectors: int = 1
    _controllers: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def key(self, code: int, theta: float) -> ContextKey:
        return ContextKey(self.part, self.neighbourhood, int(code),
                          orientation_sector(theta, self.sectors))  # fmt: skip

    def needs_rule(self, library: RuleLibrary, key: ContextKey) -> bool:
        return key.code != FREE_CONTEXT and library.find_control(key) is None

    def _controller(self, rule: ContextRule | None) -> LearnedController:
        if rule is None:
            return self.free
        cached = self._controllers.get(rule.key)
        if cached is None or cached.table is not rule.table:
            f = self.free
            cached = LearnedController(rule.table, f.rotation_weight, f.spread_weight,
                                       f.min_scale, f.step or float(f.table.actions.push_length.mean()))  # fmt: skip
            self._controllers[rule.key] = cached  # a memo of an immutable value
        return cached

    def decide(self, library: RuleLibrary, key: ContextKey, pose: np.ndarray,
               segment: Segment, availability=None) -> ContextDecision:  # fmt: skip
        """The push for ``pose`` following ``segment`` in context ``key``.

        With ``availability`` (``availability(actions, pose) -> (A,)``, which
        pushes of a set the executor can make from the pose,
        :class:`~drake_push.control.pusher_path.PushAvailability`), only the
        rule's pushes that can be made here are chosen from and judged for
        progress (a rule was learnt where its pushes could be made, which
        is not everywhere its context is read); when none can, it is a
        predicted trap.

        Raises:
            KeyError: ``key`` needs a rule the library does not have.
        """
        rule = None if key.code == FREE_CONTEXT else library.find_control(key)
        if rule is None and key.code != FREE_CONTEXT:
            raise KeyError(f"no rule for context {key}")
        controller = self._controller(rule)
        if len(controller.table.actions) == 0:
            # No push can be made here: say so, and ask for the free-space
            # push (the executor will find it blocked; the run's trap
            # detection takes it from there) rather than wait for ever.
            row, alpha = self.free.choice(pose, segment)
            return ContextDecision(self.free.table.actions[row].scaled(alpha), key, True, 0.0,
                                   -1, predicted_outcomes(self.free.table, row, alpha))  # fmt: skip
        step = controller.step or float(controller.table.actions.push_length.mean())
        wanted = wanted_motion(pose, segment, step, controller.rotation_weight)
        distance, alpha = controller.scores(wanted)
        table = controller.table
        if availability is not None:
            available = np.asarray(availability(table.actions, pose), dtype=bool)
            if not available.any():
                best = int(np.argmin(distance))  # the executor will find it blocked
                return ContextDecision(
                    table.actions[best].scaled(float(alpha[best])), key, True, 0.0,
                    best if rule is not None else -1,
                    predicted_outcomes(table, best, float(alpha[best])), float(alpha[best]),
                )  # fmt: skip
            distance = np.where(available, distance, np.inf)
            table = subset_table(table, available)
        best = int(np.argmin(distance))
        gain = progress_gain(table, wanted, controller.rotation_weight)
        action = controller.table.actions[best].scaled(float(alpha[best]))
        outcomes = predicted_outcomes(controller.table, best, float(alpha[best]))
        row = best if rule is not None else -1
        return ContextDecision(action, key, gain < TRAP_GAIN, gain, row, outcomes,
                               float(alpha[best]))  # fmt: skip


@dataclass(frozen=True)
class Relearning:
    """When a rule carried to where it does not work is learnt again.

    The paper keeps one rule per context code and never changes it. But a
    code is coarse: at 1 cm cells a part wedged in a slot and one in a
    corner both read "every neighbour blocked" (code 63), and a rule learnt
    in the corner, carried to the slot by the rule library, predicts pushes
    that the slot's walls do not allow; the run then goes round in stuck
    states it cannot leave (the pilot sweep's peg tasks,
    ``docs/benchmarks.md``). The rule is relearnt when the evidence says so:

    * the run has just met a **stuck state** (a trap or a limit cycle,
      :mod:`drake_push.control.monitor`), and
    * the sensed context's rule was learnt **elsewhere**: in another task,
      or farther than ``distance`` from the part's estimate (the
      obstacles near its trial pose may not be the ones near the part), and
    * it has not been learnt again in this run already (one relearn per
      context and run bounds the cost: a rule learnt here and still stuck
      is the context's limit, not a stale rule).

    Then the rule is learnt from trials where the part is, replaces the old
    one in the library (its :attr:`ContextRule.relearnt` one higher), and
    is carried on from there. The run also re-plans around the stuck
    state, as it always does.

    Args:
        scenario: the task's name (a rule's ``scenario`` says where it was learnt).
        distance: how far from its trial pose a rule counts as learnt
            elsewhere (m; ``context.relearn_distance``).
    """

    scenario: str
    distance: float = 0.02

    def stale(self, rule: ContextRule, estimate: np.ndarray) -> bool:
        """Whether ``rule`` was learnt elsewhere than at ``estimate``.

        >>> rule = ContextRule(ContextKey("p", "orthogonal", 63), None, (0.0, 0.0, 0.0), "slot")
        >>> here = Relearning("slot", 0.02)
        >>> here.stale(rule, np.array([0.01, 0.0, 0.0])), here.stale(rule, np.array([0.03, 0.0, 0.0]))
        (False, True)
        >>> Relearning("corner", 0.02).stale(rule, np.zeros(3))
        True
        """
        if rule.scenario != self.scenario:
            return True
        offset = np.asarray(estimate[:2], dtype=np.float64) - np.asarray(rule.pose[:2])
        return bool(np.hypot(*offset) > self.distance)


def progress_gain(table: ForwardTable, wanted: np.ndarray, rotation_weight: float) -> float:
    """The largest fraction of the wanted motion ``w`` that any action of
    ``table``, at any length up to its own, is predicted to remove:
    ``1 - min_a min_{0 <= s <= 1} |W (w - s m_a)|^2 / |W w|^2`` (``m_a`` the
    action's mean outcome, ``W = diag(1, 1, rotation_weight)``). Near 0: no
    applicable push makes progress (a short push may, which the learned
    controller's shortest push, a quarter of the full one, may overshoot:
    so the test allows any length).

    >>> from drake_push.control.actions import ActionSet
    >>> actions = ActionSet(np.zeros((2, 2)), np.array([[0.02, 0.0], [0.0, 0.02]]), np.zeros(2), np.zeros(2))
    >>> table = ForwardTable(actions, np.array([[[0.01, 0.0, 0.0]], [[0.0, -0.01, 0.0]]]), 0.3, 0.005)
    >>> progress_gain(table, np.array([0.005, 0.0, 0.0]), 0.03)  # the first action, half length
    1.0
    >>> progress_gain(table, np.array([0.0, 0.01, 0.0]), 0.03)  # both would move it the wrong way
    0.0
    """
    if len(table.actions) == 0:
        return 0.0
    w = np.array([1.0, 1.0, rotation_weight]) ** 2
    baseline = float((wanted * wanted * w).sum())
    if baseline <= 0.0:
        return 1.0
    mean = table.mean
    scale = np.clip(
        (mean * wanted * w).sum(-1) / np.maximum((mean * mean * w).sum(-1), 1e-300), 0.0, 1.0
    )
    residual = ((wanted - scale[:, None] * mean) ** 2 * w).sum(-1)
    return float(1.0 - residual.min() / baseline)


def context_cspace(scenario: Scenario) -> CSpace:
    """The C-space the local context is read on: the scenario's part,
    obstacles and table on the ``context`` settings' grid (``cell_size``,
    ``theta_slices``), anchored at the goal so the goal is a cell centre.

    This is the grid the episode's context sensor reads and rules are
    learnt for, and what a notebook draws.
    """
    settings = scenario.context
    return build_cspace(
        scenario.part,
        [o.polygon for o in scenario.obstacles],
        scenario.bounds,
        make_grid(scenario.bounds, settings.cell_size, settings.theta_slices, scenario.goal),
    )


__all__ = [
    "FREE_CONTEXT",
    "context_cspace",
    "FULL_NEIGHBOURS",
    "NEIGHBOURHOODS",
    "ORTHOGONAL_NEIGHBOURS",
    "context_code",
    "describe_context",
    "local_context",
    "LIBRARY_FORMAT",
    "LIBRARY_VERSION",
    "MAX_LIBRARY_BYTES",
    "ContextController",
    "ContextDecision",
    "ContextKey",
    "ContextRule",
    "RuleFileError",
    "RuleLibrary",
    "Relearning",
    "orientation_sector",
    "part_signature",
    "learning_curve",
    "prediction_error",
    "progress_gain",
    "subset_table",
]
