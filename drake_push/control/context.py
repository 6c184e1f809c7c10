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

Rules are learnt by trials in the simulated world
(:mod:`drake_push.sim.trials`); this module is pure numpy and imports no
pydrake.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_push.control.actions import Action, ActionSet, ForwardTable
from drake_push.control.controllers import LearnedController, wanted_motion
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
    """

    key: ContextKey
    table: ForwardTable
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scenario: str = ""
    trials: int = 0
    learn_time_s: float = 0.0

    def __deepcopy__(self, memo: dict):
        return self  # immutable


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

    def merged(self, other: RuleLibrary) -> RuleLibrary:
        """Rules of both (``other``'s win for the same key)."""
        library = self
        for rule in other.rules:
            library = library.with_rule(rule)
        return library

    def for_part(self, part: str) -> tuple[ContextRule, ...]:
        return tuple(r for r in self.rules if r.key.part == part)

    def save(self, path: str | os.PathLike) -> None:
        """Writes the library to one ``.npz`` file (whole or not at all)."""
        arrays: dict[str, np.ndarray] = {}
        header = {"format": LIBRARY_FORMAT, "rules": []}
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
                "mu_contact": t.mu_contact, "pusher_radius": t.pusher_radius,
            })  # fmt: skip
        arrays["header"] = np.array(json.dumps(header))

        def write(target: str) -> None:
            with open(target, "wb") as handle:
                np.savez_compressed(handle, **arrays)

        write_atomically(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> RuleLibrary:
        """Reads a library written by :meth:`save`.

        Raises:
            ValueError: the file is not a rule library (one message naming it).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                if header.get("format") != LIBRARY_FORMAT:
                    raise ValueError(f"format {header.get('format')!r}, not {LIBRARY_FORMAT!r}")
                rules = []
                for i, meta in enumerate(header["rules"]):
                    actions = ActionSet(
                        data[f"r{i}_points"], data[f"r{i}_vectors"],
                        data[f"r{i}_edges"], data[f"r{i}_angles"],
                    )  # fmt: skip
                    table = ForwardTable(
                        actions, data[f"r{i}_samples"], meta["mu_contact"], meta["pusher_radius"]
                    )
                    key = ContextKey(
                        meta["part"], meta["neighbourhood"], meta["code"], meta["sector"]
                    )
                    rules.append(ContextRule(
                        key, table, tuple(meta["pose"]), meta["scenario"], meta["trials"],
                        meta["learn_time_s"],
                    ))  # fmt: skip
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(f"{path}: not a rule library ({error})") from None
        return cls(tuple(rules))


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
    """

    action: Action
    key: ContextKey
    predicted_trap: bool
    gain: float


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
               segment: Segment) -> ContextDecision:  # fmt: skip
        """The push for ``pose`` following ``segment`` in context ``key``.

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
            action = self.free.act(pose, segment, np.random.default_rng(0))
            return ContextDecision(action, key, True, 0.0)
        step = controller.step or float(controller.table.actions.push_length.mean())
        wanted = wanted_motion(pose, segment, step, controller.rotation_weight)
        distance, alpha = controller.scores(wanted)
        best = int(np.argmin(distance))
        gain = progress_gain(controller.table, wanted, controller.rotation_weight)
        action = controller.table.actions[best].scaled(float(alpha[best]))
        return ContextDecision(action, key, gain < TRAP_GAIN, gain)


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
    "ContextController",
    "ContextDecision",
    "ContextKey",
    "ContextRule",
    "RuleLibrary",
    "orientation_sector",
    "part_signature",
    "progress_gain",
    "subset_table",
]
