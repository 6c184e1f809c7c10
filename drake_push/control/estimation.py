"""A contact-aware particle filter over the part's planar pose ``(x, y, theta)``.

The context sensor (:class:`drake_push.sim.context_sensor.ContextSensor`)
reports the true pose plus a position error uniform in a disc of radius
``position_noise`` and an angle error uniform in ``[-angle_noise,
angle_noise]``. Such a reading does not say "near here" but "inside this
set": the true pose lies in the disc around the reading (and within the
angle bound). Fusing readings is then intersecting their sets
(set-membership estimation, Schweppe 1968; Milanese & Vicino 1991), and
the intersection shrinks much faster than a Gaussian average would: with
``k`` uniform readings the error falls roughly as ``1 / k``, not
``1 / sqrt(k)``. Contact adds a set of its own: the part cannot penetrate an
obstacle or leave the table, so a part pushed against a wall is known to be
on the free side of it, however noisy the reading.

The belief is a weighted particle set (Thrun, Burgard & Fox, *Probabilistic
Robotics*, 2005, ch. 4.3), the one representation that holds the
intersection of discs, half-planes and the free configuration space without
approximating it. One cycle, each step returning a new belief:

1. :meth:`PoseBelief.predicted`: each particle draws one outcome of the
   executed push from its forward-table row (sampling the motion model,
   ch. 4.3 and 5), expressed in that particle's own frame, plus a small
   jitter; ``None`` says the part did not move (the push was blocked or not
   made). Given a collision checker, obstacles stop the particles as they
   stop the part, so a push into a wall piles them up against it.
2. :meth:`PoseBelief.updated`: Bayes' rule with the sensor's set as a soft
   indicator likelihood (weight 1 inside, ``outside_likelihood`` outside).
3. :meth:`PoseBelief.constrained`: the same with the free configuration
   space as the set (a :class:`~drake_push.planning.collision.CollisionChecker`).

After a reweighting step the set is resampled when its effective sample
size falls below ``resample_fraction * N`` (systematic resampling, Thrun et
al. table 4.4's low-variance sampler), then roughened (Gordon, Salmond &
Smith 1993) so that repeated readings at rest keep refining the
intersection instead of collapsing onto a few copies.

Every step is vectorised over the particles; the randomness comes only from
the ``numpy.random.Generator`` passed in, so a belief is a pure function of
its inputs and the generator's state. Beliefs are immutable (their arrays
are read-only), which suits a Drake ``LeafSystem`` holding one as abstract
state.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drake_push.angles import angle_difference
from drake_push.planning.collision import CollisionChecker


@dataclass(frozen=True)
class FilterSettings:
    """The particle filter's settings (immutable).

    Attributes:
        particles: number of particles ``N``.
        position_noise: radius (m) of the sensor's position-error disc.
        angle_noise: bound (rad) of the sensor's angle error.
        angle_floor: the smallest angle bound used (rad): with
            ``angle_noise = 0`` the reading's angle is exact, and a set of
            width 0 would be a degenerate distribution.
        position_jitter: process-noise floor (m, standard deviation per
            axis) added by every prediction, blocked pushes included.
        angle_jitter: process-noise floor (rad) added by every prediction.
        outcome_jitter: further jitter of a push's outcome, as a fraction of
            the standard deviation of its forward-table samples (kernel
            smoothing of the table's finite sample).
        outside_likelihood: the likelihood of a particle outside a set
            (reading or free space) relative to one inside; > 0 so that the
            weights never all vanish.
        edge_fraction: width of the sensor set's soft edge (a logistic step)
            as a fraction of its bound.
        resample_fraction: resample when the effective sample size falls
            below this fraction of ``particles``.
        roughening: Gordon et al.'s ``K``: after resampling each coordinate
            is jittered by ``K * E * N ** (-1/3)``, ``E`` its range over the
            particles.
        penetration_tolerance: clearance (m) below which a particle is taken
            to penetrate (compliant contact lets the part sink in a little).
    """

    particles: int = 400
    position_noise: float = 0.01
    angle_noise: float = 0.0
    angle_floor: float = 1e-4
    position_jitter: float = 2e-4
    angle_jitter: float = 1e-3
    outcome_jitter: float = 0.2
    outside_likelihood: float = 1e-3
    edge_fraction: float = 0.05
    resample_fraction: float = 0.5
    roughening: float = 0.2
    penetration_tolerance: float = 1e-3

    def __post_init__(self) -> None:
        if self.particles < 1:
            raise ValueError(f"particles must be at least 1, not {self.particles}")
        if self.position_noise <= 0:
            raise ValueError(f"position_noise must be positive, not {self.position_noise}")
        if self.angle_noise < 0 or self.angle_floor <= 0:
            raise ValueError("angle_noise must be >= 0 and angle_floor > 0")
        if not 0 < self.outside_likelihood < 1:
            raise ValueError(f"outside_likelihood must be in (0, 1), not {self.outside_likelihood}")
        if not 0 <= self.resample_fraction <= 1:
            raise ValueError(f"resample_fraction must be in [0, 1], not {self.resample_fraction}")
        for name in ("position_jitter", "angle_jitter", "outcome_jitter", "roughening",
                     "penetration_tolerance"):  # fmt: skip
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")
        if self.edge_fraction <= 0:
            raise ValueError(f"edge_fraction must be positive, not {self.edge_fraction}")

    @property
    def angle_bound(self) -> float:
        """The angle bound used: ``angle_noise``, at least ``angle_floor``."""
        return max(self.angle_noise, self.angle_floor)


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)  # arrays: equal beliefs are the same object
class PoseBelief:
    """A weighted particle set over ``(x, y, theta)`` (immutable: each step
    returns a new belief).

    Angles are unwrapped like the sensor's (continuous with the true
    angle), and every step keeps them so.

    Attributes:
        particles: ``(N, 3)`` poses, world frame, read-only.
        weights: ``(N,)`` normalised weights (finite, >= 0, sum 1), read-only.
        settings: the filter's settings.

    >>> belief = PoseBelief.initial([0.1, 0.2, 0.3], FilterSettings(), np.random.default_rng(0))
    >>> belief.particles.shape, round(float(belief.weights.sum()), 12)
    ((400, 3), 1.0)
    >>> bool(np.linalg.norm(belief.estimate()[:2] - [0.1, 0.2]) < 0.002)
    True
    """

    particles: np.ndarray
    weights: np.ndarray
    settings: FilterSettings = field(default_factory=FilterSettings)

    def __post_init__(self) -> None:
        particles = np.array(self.particles, dtype=np.float64)
        weights = np.array(self.weights, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3 or len(particles) == 0:
            raise ValueError(f"particles must be (N, 3) with N >= 1, not {particles.shape}")
        if weights.shape != (len(particles),):
            raise ValueError(f"weights must be ({len(particles)},), not {weights.shape}")
        if not (np.isfinite(particles).all() and np.isfinite(weights).all()):
            raise ValueError("particles and weights must be finite")
        total = weights.sum()
        if (weights < 0).any() or total <= 0:
            raise ValueError("weights must be >= 0 with a positive sum")
        object.__setattr__(self, "particles", _read_only(particles))
        object.__setattr__(self, "weights", _read_only(weights / total))

    def __deepcopy__(self, memo: dict):
        return self  # immutable; Drake copies abstract state on every update

    def __len__(self) -> int:
        return len(self.particles)

    @classmethod
    def initial(
        cls, reading: npt.ArrayLike, settings: FilterSettings, rng: np.random.Generator
    ) -> PoseBelief:
        """Particles spread uniformly over the set consistent with one
        reading: the disc of radius ``position_noise`` about the reading's
        position, and the angle within ``settings.angle_bound`` of its
        angle; equal weights.

        Args:
            reading: the sensor's ``(x, y, theta)``.
            settings: the filter's settings.
            rng: the source of the particles.
        """
        reading = _pose(reading)
        count = settings.particles
        radius = settings.position_noise * np.sqrt(rng.random(count))
        direction = rng.uniform(-np.pi, np.pi, count)
        particles = np.empty((count, 3))
        particles[:, 0] = reading[0] + radius * np.cos(direction)
        particles[:, 1] = reading[1] + radius * np.sin(direction)
        particles[:, 2] = reading[2] + settings.angle_bound * rng.uniform(-1.0, 1.0, count)
        return cls(particles, np.full(count, 1.0 / count), settings)

    # Steps.

    def predicted(
        self,
        push_outcomes: npt.ArrayLike | None,
        rng: np.random.Generator,
        checker: CollisionChecker | None = None,
    ) -> PoseBelief:
        """The belief after one executed push.

        Particle ``i`` at ``(x, y, theta)`` draws one outcome ``(dx, dy,
        dtheta)`` of ``push_outcomes`` (in the part's starting frame) and
        moves to ``(x, y) + R(theta) (dx, dy)``, ``theta + dtheta``, plus a
        zero-mean normal jitter of standard deviation ``outcome_jitter *
        std(outcomes) + floor`` per coordinate (the floor:
        ``position_jitter``, ``angle_jitter``). Weights are unchanged.

        Args:
            push_outcomes: ``(S, 3)`` outcome samples of the executed push
                (a :class:`~drake_push.control.actions.ForwardTable` row,
                ``table.samples[action]``), or ``None`` when the part did not
                move (the push was blocked or not made): only the floor's
                jitter is added.
            rng: the source of the draws and the jitter.
            checker: if given, obstacles stop the part: a particle whose new
                pose penetrates (clearance below ``-penetration_tolerance``)
                while its old one did not is put back along the straight
                line from old to new, at the furthest point found clear
                (bisection, 12 halvings, about ``|step| / 4000``;
                touching, not at the tolerance's depth), as a
                quasi-static part pushed into a wall stays against it. This
                is what piles particles up at a wall the part is pushed
                into; without it :meth:`constrained` can only discard them.
        """
        settings = self.settings
        count = len(self)
        floor = np.array(
            [settings.position_jitter, settings.position_jitter, settings.angle_jitter]
        )
        moved = np.array(self.particles)
        if push_outcomes is None:
            scale = floor
        else:
            outcomes = np.asarray(push_outcomes, dtype=np.float64).reshape(-1, 3)
            if len(outcomes) == 0 or not np.isfinite(outcomes).all():
                raise ValueError("push_outcomes must be a non-empty finite (S, 3) array")
            drawn = outcomes[rng.integers(len(outcomes), size=count)]
            c, s = np.cos(moved[:, 2]), np.sin(moved[:, 2])
            moved[:, 0] += c * drawn[:, 0] - s * drawn[:, 1]
            moved[:, 1] += s * drawn[:, 0] + c * drawn[:, 1]
            moved[:, 2] += drawn[:, 2]
            scale = settings.outcome_jitter * outcomes.std(axis=0) + floor
        moved += rng.normal(size=(count, 3)) * scale
        if checker is not None:
            moved = _stopped(self.particles, moved, checker, settings.penetration_tolerance)
        return PoseBelief(moved, self.weights, settings)

    def updated(self, reading: npt.ArrayLike, rng: np.random.Generator) -> PoseBelief:
        """The belief after one sensor reading (Bayes' rule), resampled if
        its effective sample size has fallen too low.

        The likelihood of the reading given particle ``i`` is the sensor's
        set as a soft indicator, a product over position and angle of::

            L(e) = eps + (1 - eps) * sigmoid((bound - e) / (edge_fraction * bound))

        with ``e`` the particle's distance from the reading's position
        (bound ``position_noise``) or its angle's difference from the
        reading's (bound ``angle_bound``), and ``eps =
        outside_likelihood``: 1 inside the set, ``eps`` outside, a steep step
        at its edge. Then ``w_i <- w_i L_i / sum_j w_j L_j``.

        With ``angle_noise = 0`` the reading's angle is exact: every
        particle takes it, and only the position is weighed (a set of width
        ``angle_floor`` would discard nearly every particle a push has
        turned, and the belief would keep collapsing onto a few).

        When the reading is inconsistent with the whole belief (its marginal
        likelihood ``sum_j w_j L_j`` is at most ``10 eps``: every particle
        lies clearly outside its set), the belief is re-seeded from the
        reading (:meth:`initial`): what was known before is dropped rather
        than letting the weights collapse.
        """
        settings = self.settings
        reading = _pose(reading)
        particles = self.particles
        distance = np.hypot(particles[:, 0] - reading[0], particles[:, 1] - reading[1])
        likelihood = _soft_indicator(distance, settings.position_noise, settings)
        if settings.angle_noise == 0.0:
            particles = np.array(particles)
            particles[:, 2] = reading[2]
        else:
            angle_error = np.abs(angle_difference(particles[:, 2], reading[2]))
            likelihood = likelihood * _soft_indicator(angle_error, settings.angle_bound, settings)
        evidence = float(self.weights @ likelihood)
        if evidence <= 10.0 * settings.outside_likelihood:
            return PoseBelief.initial(reading, settings, rng)
        belief = PoseBelief(particles, self.weights * likelihood, settings)
        return belief.resampled(rng)

    def constrained(self, checker: CollisionChecker, rng: np.random.Generator) -> PoseBelief:
        """The belief given that the part penetrates no obstacle and stays
        on the table, resampled if its effective sample size has fallen too
        low.

        A particle whose clearance (:meth:`CollisionChecker.clearance`) is
        below ``-penetration_tolerance`` has its weight multiplied by
        ``outside_likelihood``. After resampling, a roughened particle that
        penetrates is put back at its parent, so roughening never undoes
        the constraint. If every particle penetrates, their relative weights
        are unchanged (the constraint tells nothing among them).

        Args:
            checker: the part, the obstacles and the table's bounds.
            rng: the source of the resampling.
        """
        settings = self.settings
        penetrating = checker.clearance(self.particles) < -settings.penetration_tolerance
        factor = np.where(penetrating, settings.outside_likelihood, 1.0)
        belief = PoseBelief(self.particles, self.weights * factor, settings)
        if not belief.needs_resampling:
            return belief
        parents = systematic_resample(belief.weights, rng)
        roughened = belief._roughened(self.particles[parents], rng)
        bad = checker.clearance(roughened) < -settings.penetration_tolerance
        roughened[bad] = self.particles[parents[bad]]
        stuck = bad & penetrating[parents]  # parents that penetrate themselves
        return PoseBelief(roughened, np.where(stuck, settings.outside_likelihood, 1.0), settings)

    def resampled(self, rng: np.random.Generator) -> PoseBelief:
        """This belief, or when :attr:`needs_resampling` a systematically
        resampled and roughened one with equal weights.

        Systematic resampling (Thrun et al. table 4.4) draws one uniform
        ``u`` in ``[0, 1/N)`` and takes the particle whose cumulative weight
        interval holds each of ``u + k / N``: each particle is copied
        ``floor(N w_i)`` or ``ceil(N w_i)`` times. Roughening (Gordon et al.
        1993) then adds to each coordinate a normal jitter of standard
        deviation ``roughening * max(E, edge) * N ** (-1/3)``, with ``E``
        the coordinate's range over the resampled particles and ``edge``
        the sensor set's edge width (so copies of one particle still
        spread a little).
        """
        if not self.needs_resampling:
            return self
        parents = systematic_resample(self.weights, rng)
        particles = self._roughened(self.particles[parents], rng)
        return PoseBelief(particles, np.full(len(self), 1.0 / len(self)), self.settings)

    # Summaries.

    @property
    def effective_sample_size(self) -> float:
        """``1 / sum w_i^2``: ``N`` for equal weights, 1 for one particle."""
        return float(1.0 / (self.weights @ self.weights))

    @property
    def needs_resampling(self) -> bool:
        return self.effective_sample_size < self.settings.resample_fraction * len(self)

    def estimate(self) -> np.ndarray:
        """``(x, y, theta)``: the weighted mean position and the weighted
        circular mean angle, ``theta_ref + atan2(sum w sin d, sum w cos d)``
        with ``d`` each angle's wrapped difference from ``theta_ref``, the
        heaviest particle's angle (so the estimate stays unwrapped, as the
        particles are)."""
        offsets = self._angle_offsets()
        mean_offset = np.arctan2(self.weights @ np.sin(offsets), self.weights @ np.cos(offsets))
        reference = self.particles[np.argmax(self.weights), 2]
        position = self.weights @ self.particles[:, :2]
        return np.array([position[0], position[1], reference + mean_offset])

    def spread(self) -> np.ndarray:
        """``(3,)`` weighted standard deviation of x, y and theta (theta's
        about the circular mean, of wrapped differences)."""
        mean = self.estimate()
        deviation = np.empty_like(self.particles)
        deviation[:, :2] = self.particles[:, :2] - mean[:2]
        deviation[:, 2] = angle_difference(self.particles[:, 2], mean[2])
        return np.sqrt(self.weights @ deviation**2)

    # Helpers.

    def _angle_offsets(self) -> np.ndarray:
        reference = self.particles[np.argmax(self.weights), 2]
        return angle_difference(self.particles[:, 2], reference)

    def _roughened(self, particles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        settings = self.settings
        reference = particles[0, 2]
        offsets = angle_difference(particles[:, 2], reference)
        extent = np.array([
            np.ptp(particles[:, 0]), np.ptp(particles[:, 1]), np.ptp(offsets),
        ])  # fmt: skip
        edge = settings.edge_fraction * np.array(
            [settings.position_noise, settings.position_noise, settings.angle_bound]
        )
        scale = settings.roughening * np.maximum(extent, edge) * len(particles) ** (-1.0 / 3.0)
        return particles + rng.normal(size=particles.shape) * scale


def _pose(reading: npt.ArrayLike) -> np.ndarray:
    pose = np.asarray(reading, dtype=np.float64).reshape(-1)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(f"a reading is a finite (x, y, theta), not {reading!r}")
    return pose


def _stopped(
    start: np.ndarray, end: np.ndarray, checker: CollisionChecker, tolerance: float
) -> np.ndarray:
    """``end``, with each pose that penetrates while its ``start`` does not
    moved back along the line from ``start`` to the furthest fraction of it
    found clear by bisection."""
    end = np.array(end)
    index = np.flatnonzero(checker.clearance(end) < -tolerance)
    if len(index) == 0:
        return end
    start_clearance = checker.clearance(start[index])
    keep = start_clearance >= -tolerance
    index, start_clearance = index[keep], start_clearance[keep]
    if len(index) == 0:
        return end
    # Stopped touching (clearance 0), not at the tolerance's depth; a start
    # already within the tolerance stays clear at its own depth.
    target = np.minimum(start_clearance, 0.0)
    low, high = np.zeros(len(index)), np.ones(len(index))  # clear at low, not at high
    step = end[index] - start[index]
    for _ in range(12):
        middle = 0.5 * (low + high)
        clear = checker.clearance(start[index] + middle[:, None] * step) >= target
        low = np.where(clear, middle, low)
        high = np.where(clear, high, middle)
    end[index] = start[index] + low[:, None] * step
    return end


def _soft_indicator(error: np.ndarray, bound: float, settings: FilterSettings) -> np.ndarray:
    """``eps + (1 - eps) sigmoid((bound - error) / width)``, computed
    without overflow (``0.5 (1 + tanh(z / 2))`` is the logistic)."""
    eps = settings.outside_likelihood
    z = (bound - error) / (settings.edge_fraction * bound)
    return eps + (1.0 - eps) * 0.5 * (1.0 + np.tanh(0.5 * z))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``N`` particles drawn by systematic (low-variance)
    resampling of normalised ``weights`` ``(N,)`` (Thrun et al. table 4.4):
    particle ``i`` is drawn ``floor(N w_i)`` or ``ceil(N w_i)`` times.

    >>> systematic_resample(np.array([0.5, 0.25, 0.25, 0.0]), np.random.default_rng(0)).tolist()
    [0, 0, 1, 2]
    """
    count = len(weights)
    positions = (rng.random() + np.arange(count)) / count
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # rounding must not leave a position past the end
    return np.searchsorted(cumulative, positions, side="right")
