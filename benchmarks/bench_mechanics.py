"""Benchmarks of the quasi-static pushing model and the free-space controllers.

Prints, as Markdown:

* predictions per second of ``quasistatic_twist`` batched (10^5 random L-shape
  pushes, a fresh three-point distribution each, one core; target >= 10^5/s);
* the time to build the L-shape's 120-action forward table (pushes of
  d = 2 cm integrated) over 100 sampled distributions (target < 0.5 s);
* the Yu et al. 2016 reproduction (90 mm steel square, 9.5 mm round pusher,
  mu = 0.25, 150 mm push) beside the published means on four surfaces;
* rollout success of the three controllers on the paper's two L-shape tasks.

Run:
    python benchmarks/bench_mechanics.py [--seeds 10]
"""

from __future__ import annotations

import argparse

import numpy as np
from common import best_time

from drake_push.control import (
    GeometricController,
    HandCodedController,
    LearnedController,
    build_forward_table,
    generate_actions,
    rollout,
)
from drake_push.mechanics import (
    quasistatic_twist,
    sample_three_point_supports,
    simulate_push,
    uniform_supports,
)
from drake_push.planning.types import Segment
from drake_push.polygon import Polygon
from drake_push.shapes import shape

YU_2016 = {
    "abs": (40.1, -67.6, 74.7),
    "delrin": (38.8, -50.7, 78.5),
    "plywood": (36.4, -93.6, 70.2),
    "polyurethane": (40.2, -85.0, 69.3),
}
L_TASKS = [(0.40, 0.40, 0.8), (0.40, 0.40, 1.57)]


def random_pushes(polygon: Polygon, count: int, rng: np.random.Generator):
    v = polygon.vertices
    e = rng.integers(len(v), size=count)
    a, b = v[e], v[(e + 1) % len(v)]
    point = a + rng.uniform(0.02, 0.98, (count, 1)) * (b - a)
    normal = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    angle = rng.uniform(-np.radians(60), np.radians(60), count)
    c, s = np.cos(angle), np.sin(angle)
    velocity = np.stack(
        [c * normal[:, 0] - s * normal[:, 1], s * normal[:, 0] + c * normal[:, 1]], 1
    )
    return point, normal, 0.01 * velocity


def bench_predictions(count: int = 100_000) -> None:
    rng = np.random.default_rng(0)
    polygon = shape("L")
    supports = sample_three_point_supports(polygon, count, rng)
    p, n, v = random_pushes(polygon, count, rng)
    print("## quasistatic_twist, batched (one core)\n")
    print("| pusher friction | predictions/s (best of 5, 10^5 batch) |")
    print("| --- | --- |")
    for mu in (0.0, 0.3, 1.0, np.inf):
        t = best_time(lambda mu=mu: quasistatic_twist(supports.points, supports.loads, p, n, v, mu))
        print(f"| {mu} | {count / t:,.0f} |")
    uniform = uniform_supports(polygon, 20)
    t = best_time(
        lambda: quasistatic_twist(uniform.points, uniform.loads, p[:2000], n[:2000], v[:2000], 0.3),
        repeats=2,
    )
    print(f"| 0.3, uniform ({len(uniform.loads)} supports) | {2000 / t:,.0f} |")
    print()


def bench_table() -> None:
    polygon = shape("L")
    actions = generate_actions(polygon)
    supports = sample_three_point_supports(polygon, 100, np.random.default_rng(1))
    print(f"## Forward table: L-shape, {len(actions)} actions x 100 distributions, d = 2 cm\n")
    print("| integration steps per push (midpoint rule) | build time (best of 5) |")
    print("| --- | --- |")
    for steps in (5, 10, 20):
        t = best_time(
            lambda steps=steps: build_forward_table(polygon, actions, supports, steps=steps)
        )
        print(f"| {steps} | {t:.3f} s |")
    print()


def bench_yu() -> None:
    side, radius = 0.09, 0.00475
    square = Polygon(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2)
    print("## Yu et al. 2016 (Table IV): 90 mm square, 150 mm push, contact 18 mm off centre\n")
    print("| | x (mm) | y (mm) | theta (deg) |")
    print("| --- | --- | --- | --- |")
    for name, (x, y, th) in YU_2016.items():
        print(f"| published, {name} | {x:.1f} | {y:.1f} | {th:.1f} |")
    mean = np.mean(list(YU_2016.values()), axis=0)
    print(f"| published, mean of four | {mean[0]:.1f} | {mean[1]:.1f} | {mean[2]:.1f} |")
    for resolution, mu in ((20, 0.25), (40, 0.25), (20, 0.0), (20, 0.5)):
        supports = uniform_supports(square, resolution)
        trail = simulate_push(
            square, supports, [-0.018, side / 2 + radius], [0, -0.15], mu, radius, 300
        )
        x, y, th = trail.displacement
        print(
            f"| model, uniform {len(supports.loads)} supports, mu {mu} "
            f"| {x * 1e3:.1f} | {y * 1e3:.1f} | {np.degrees(th):.1f} |"
        )
    print()


def bench_rollouts(seeds: int) -> None:
    polygon = shape("L")
    table = build_forward_table(
        polygon,
        generate_actions(polygon),
        sample_three_point_supports(polygon, 100, np.random.default_rng(2)),
    )
    controllers = {
        "learned": LearnedController.from_table(polygon, table),
        "geometric": GeometricController(polygon),
        "hand-coded": HandCodedController(polygon),
    }
    print(f"## Free-space rollouts: L-shape to (0, 0, 0), noise +/-10 deg, 1 cm; {seeds} seeds\n")
    print(
        "| task start | controller | success | pushes (mean of successes) | final error (mm, rad, mean) |"
    )
    print("| --- | --- | --- | --- | --- |")
    for start in L_TASKS:
        for name, controller in controllers.items():
            runs = [
                rollout(
                    polygon,
                    controller,
                    [Segment(start, (0.0, 0.0, 0.0))],
                    np.random.default_rng(seed),
                    max_pushes=300,
                )  # fmt: skip
                for seed in range(seeds)
            ]
            ok = [r for r in runs if r.success]
            pushes = np.mean([r.pushes for r in ok]) if ok else float("nan")
            err = np.mean([r.final_error for r in runs], axis=0)
            print(
                f"| {start} | {name} | {len(ok)}/{seeds} | {pushes:.0f} "
                f"| {err[0] * 1e3:.1f}, {err[1]:.3f} |"
            )
    print()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--seeds", type=int, default=10, help="rollout seeds per task and controller"
    )
    args = parser.parse_args()
    bench_predictions()
    bench_table()
    bench_yu()
    bench_rollouts(args.seeds)


if __name__ == "__main__":
    main()
