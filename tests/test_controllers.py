"""Actions, the forward table, the three controllers and the free-space rollout
(drake_push.control)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.control import (
    NO_NOISE,
    Action,
    ForwardTable,
    GeometricController,
    HandCodedController,
    LearnedController,
    advance_segment,
    build_forward_table,
    generate_actions,
    rollout,
    segment_progress,
    wanted_motion,
)
from drake_push.control.actions import boundary_distance, reachable
from drake_push.control.controllers import ROTATE_CCW, ROTATE_CW, TRANSLATE
from drake_push.control.rollout import compose, pose_error
from drake_push.mechanics import (
    CCW,
    CW,
    PUSHER_RADIUS,
    pusher_start,
    rotation_sense,
    sample_three_point_supports,
)
from drake_push.planning.types import Segment
from drake_push.shapes import shape

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

L_TASKS = [(0.40, 0.40, 0.8), (0.40, 0.40, 1.57)]
GOAL = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def l_table() -> ForwardTable:
    polygon = shape("L")
    supports = sample_three_point_supports(polygon, 60, np.random.default_rng(4))
    return build_forward_table(polygon, generate_actions(polygon), supports)


def cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


# --- actions and the table ------------------------------------------------------


@pytest.mark.parametrize("name, count", [("L", 120), ("square", 80), ("T", 150), ("U", 160)])
def test_action_set_follows_the_paper(name, count):
    """k = 4 points per edge, l = 5 directions within 60 deg, d = 2 cm. The T loses the
    two points (x 5 directions) closer than the pusher radius to its concave corners."""
    polygon = shape(name)
    actions = generate_actions(polygon)
    assert len(actions) == count
    assert np.all(boundary_distance(polygon, actions.points) < 1e-12)
    np.testing.assert_allclose(actions.push_length, 0.02)
    normal = actions.inward_normals
    angle = np.arctan2(cross2(normal, actions.vectors), (normal * actions.vectors).sum(1))
    np.testing.assert_allclose(angle, actions.angles, atol=1e-12)
    assert np.abs(angle).max() == pytest.approx(np.radians(60))
    assert sorted(set(np.round(np.degrees(angle)).astype(int))) == [-60, -30, 0, 30, 60]
    # Every inward normal points into the part.
    assert polygon.contains(actions.points + 1e-4 * normal).all()


def test_a_notch_narrower_than_the_pusher_is_excluded():
    u = shape("U")  # 5 cm wide notch, 4.5 cm deep
    small = generate_actions(u, pusher_radius=0.005)
    big = generate_actions(u, pusher_radius=0.03)  # a 6 cm disc cannot enter
    assert len(small) == 160 and 0 < len(big) < 160
    notch_bottom = np.flatnonzero(np.isclose(u.edges[:, :, 1], u.vertices[4, 1]).all(axis=1))
    assert not np.isin(big.edges, notch_bottom).any()
    assert np.isin(small.edges, notch_bottom).any()
    centres = pusher_start(u, big.points, 0.03)
    assert np.all(boundary_distance(u, centres) >= 0.03 * (1 - 1e-9))
    assert not reachable(u, small.points[np.isin(small.edges, notch_bottom)], 0.03).any()


def test_forward_table_round_trips_through_npz(tmp_path, l_table):
    path = tmp_path / "table.npz"
    l_table.save(path)
    loaded = ForwardTable.load(path)
    np.testing.assert_array_equal(loaded.samples, l_table.samples)
    np.testing.assert_array_equal(loaded.actions.points, l_table.actions.points)
    np.testing.assert_array_equal(loaded.actions.vectors, l_table.actions.vectors)
    assert loaded.mu_contact == l_table.mu_contact
    assert loaded.pusher_radius == l_table.pusher_radius == PUSHER_RADIUS


def test_forward_table_predictions_are_physical(l_table):
    assert l_table.samples.shape == (120, 60, 3)
    mean, spread = l_table.mean, l_table.spread
    # A push of 2 cm moves the centre of mass at most 2 cm (quasi-static: the part
    # never outruns the pusher) and always along the push's half-plane.
    moved = np.linalg.norm(l_table.samples[..., :2], axis=-1)
    assert moved.max() <= 0.02 + 1e-9
    assert np.all((mean[:, :2] * l_table.actions.vectors).sum(1) > 0)
    # The rotation agrees with Mason's rule at the push's start (the centre of mass
    # is the same for every sample) for every push along an edge normal; oblique
    # pushes slide, and a few slide off onto a corner and turn back.
    actions = l_table.actions
    sense = rotation_sense(actions.points, actions.inward_normals, actions.vectors, 0.3)
    agree = np.sign(l_table.samples[..., 2]) == sense[:, None]
    normal = (sense != 0) & (actions.angles == 0)
    assert normal.sum() == 24 and agree[normal].all()
    assert agree[sense != 0].mean() > 0.95
    assert spread[:, 2].max() > 0.01  # the unknown support matters


# --- wanted motion --------------------------------------------------------------


def test_wanted_motion_is_the_next_step_in_the_part_frame():
    segment = Segment((0.0, 0.0, np.pi / 2), (1.0, 0.0, np.pi / 2))
    wanted = wanted_motion(np.array([0.3, 0.01, np.pi / 2]), segment, 0.02, 0.03)
    # World step (0.02, -0.01, 0) seen from a part turned by 90 degrees.
    np.testing.assert_allclose(wanted, [-0.01, -0.02, 0.0], atol=1e-12)
    assert segment_progress(np.array([0.3, 0.01, np.pi / 2]), segment, 0.03) == pytest.approx(0.3)
    end = wanted_motion(np.array([1.0, 0.0, np.pi / 2]), segment, 0.02, 0.03)
    np.testing.assert_allclose(end, 0.0, atol=1e-12)


# --- controllers ----------------------------------------------------------------


def test_learned_controller_inverts_the_table(l_table):
    controller = LearnedController(l_table, rotation_weight=0.03, spread_weight=0.0)
    for index in (0, 17, 63, 119):
        wanted = l_table.mean[index]
        distance, alpha = controller.scores(wanted)
        assert int(np.argmin(distance)) == index
        assert alpha[index] == pytest.approx(1.0)
    # Half the wanted motion: the same push at half length.
    distance, alpha = controller.scores(0.5 * l_table.mean[17])
    assert int(np.argmin(distance)) == 17 and alpha[17] == pytest.approx(0.5)


def test_learned_controller_act_is_stateless(l_table):
    controller = LearnedController.from_table(shape("L"), l_table)
    segment = Segment((0.4, 0.4, 0.8), GOAL)
    pose = np.array([0.3, 0.32, 0.6])
    first = controller.act(pose, segment, np.random.default_rng(0))
    again = controller.act(pose, segment, np.random.default_rng(1))
    assert first == again and isinstance(first, Action)


@pytest.mark.parametrize("direction", [0.0, 1.0, 2.5, -2.0])
def test_translation_pushes_go_through_the_centre_of_mass(direction):
    polygon = shape("L")
    for controller in (HandCodedController(polygon), GeometricController(polygon)):
        # Pure translation wanted along the heading `direction` (world = part frame here).
        segment = Segment((0.0, 0.0, 0.0), (np.cos(direction), np.sin(direction), 0.0))
        action = controller.act(np.zeros(3), segment, np.random.default_rng(0))
        u = action.vector / np.linalg.norm(action.vector)
        assert u == pytest.approx([np.cos(direction), np.sin(direction)], abs=1e-9)
        assert abs(cross2(action.point - polygon.centroid, u)) < 1e-9  # the line hits the COM
        assert boundary_distance(polygon, action.point[None])[0] < 1e-12
        assert (polygon.centroid - action.point) @ u > 0  # pushing from behind


@pytest.mark.parametrize("turn, sense", [(0.6, CCW), (-0.6, CW)])
def test_rotation_pushes_turn_the_wanted_way(turn, sense):
    polygon = shape("L")
    segment = Segment((0.0, 0.0, 0.0), (0.05, 0.02, turn))
    hand = HandCodedController(polygon)
    assert hand.behaviour(np.array([0.01, 0.0, turn])) == (ROTATE_CCW if turn > 0 else ROTATE_CW)
    assert hand.behaviour(np.array([0.01, 0.0, 0.01])) == TRANSLATE
    geometric = GeometricController(polygon)
    for controller in (hand, geometric):
        action = controller.act(np.zeros(3), segment, np.random.default_rng(0))
        normal = _normal_at(polygon, action.point)
        assert rotation_sense(action.point, normal, action.vector, 0.3, polygon.centroid) == sense


def _normal_at(polygon, point):
    a, b = polygon.edges[:, 0], polygon.edges[:, 1]
    d = b - a
    t = np.clip(((point - a) * d).sum(1) / (d * d).sum(1), 0, 1)
    edge = np.linalg.norm(point - (a + t[:, None] * d), axis=1).argmin()
    n = np.array([-d[edge, 1], d[edge, 0]])
    return n / np.linalg.norm(n)


def test_geometric_rule_pushes_the_edge_furthest_behind_the_centre():
    polygon = shape("L")
    # Wanted: translate along +x and turn CCW: the ray from the COM along -x leaves the
    # L through its left side (x = min), so that edge (or, failing it, a neighbour) is used.
    segment = Segment((0.0, 0.0, 0.0), (0.1, 0.0, 0.5))
    action = GeometricController(polygon).act(np.zeros(3), segment, np.random.default_rng(0))
    assert action.x == pytest.approx(polygon.vertices[:, 0].min())
    assert np.linalg.norm(action.vector) == pytest.approx(0.01)  # the short push


# --- rollouts -------------------------------------------------------------------


@pytest.mark.parametrize("start", L_TASKS)
def test_learned_controller_reaches_the_paper_goals(start, l_table):
    polygon = shape("L")
    controller = LearnedController.from_table(polygon, l_table)
    for seed in range(3):
        run = rollout(polygon, controller, [Segment(start, GOAL)], np.random.default_rng(seed))
        assert run.success, (seed, run.final_error)
        distance, angle = run.final_error
        assert distance <= 0.01 and angle <= 0.1
        assert run.pushes < 80  # about 0.57 m of travel in 2 cm pushes


def test_geometric_controller_reaches_the_goal_without_noise():
    polygon = shape("L")
    run = rollout(
        polygon,
        GeometricController(polygon),
        [Segment(L_TASKS[0], GOAL)],
        np.random.default_rng(0),
        noise=NO_NOISE,
    )
    assert run.success


def test_rollout_is_reproducible_and_follows_segments(l_table):
    polygon = shape("L")
    controller = LearnedController.from_table(polygon, l_table)
    segments = [
        Segment((0.3, 0.0, 0.0), (0.3, 0.2, 0.0)),
        Segment((0.3, 0.2, 0.0), (0.0, 0.2, 0.5)),
    ]
    a = rollout(polygon, controller, segments, np.random.default_rng(5))
    b = rollout(polygon, controller, segments, np.random.default_rng(5))
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.success
    assert a.segment_index[0] == 0 and a.segment_index[-1] == 1
    assert np.all(np.diff(a.segment_index) >= 0)
    # The first leg goes up the y axis before the second turns left: the path's
    # furthest point in y comes before its furthest in -x.
    assert np.argmax(a.poses[:, 1] > 0.15) < np.argmax(a.poses[:, 0] < 0.1)
    # Estimates stay within the 1 cm sensing ball of the true poses.
    assert np.linalg.norm(a.estimates[:, :2] - a.poses[:-1, :2], axis=1).max() <= 0.01


def test_compose_and_error():
    pose = compose(np.array([1.0, 2.0, np.pi / 2]), np.array([0.1, 0.0, 0.2]))
    np.testing.assert_allclose(pose, [1.0, 2.1, np.pi / 2 + 0.2])
    assert pose_error(np.array([0, 0, 2 * np.pi - 0.05]), np.zeros(3))[1] == pytest.approx(0.05)


def test_pusher_placed_from_the_estimate_lands_where_it_meets_the_part():
    from drake_push.control.rollout import execute_push
    from drake_push.mechanics import SupportDistribution

    polygon = shape("square")  # 9 cm, centred
    d = sample_three_point_supports(polygon, 1, np.random.default_rng(3))
    supports = SupportDistribution(d.points[0], d.loads[0])
    action = Action(0.0, -0.045, 0.0, 0.02)  # bottom edge centre, pushed up
    direct = execute_push(polygon, supports, action, 0.0, 0.3)
    exact = execute_push(polygon, supports, action, 0.0, 0.3, estimate_error=np.zeros(3))
    np.testing.assert_allclose(exact, direct, atol=1e-4)  # approach, then the same push
    # Believed 1 cm further right: the disc lands 1 cm right of the centre and turns the part.
    shifted = execute_push(polygon, supports, action, 0.0, 0.3, estimate_error=[0.01, 0, 0])
    assert shifted[2] > 0.01 and shifted[1] > 0.015
    # Believed 6 cm to the right: the disc passes beside the part.
    missed = execute_push(polygon, supports, action, 0.0, 0.3, estimate_error=[0.06, 0, 0])
    np.testing.assert_array_equal(missed, 0.0)


# --- The segment-advance rule ---------------------------------------------

#: An L-shaped path: along x, then along y while turning a quarter turn.
PATH = (
    Segment((0.0, 0.0, 0.0), (0.2, 0.0, 0.0)),
    Segment((0.2, 0.0, 0.0), (0.2, 0.2, np.pi / 2)),
    Segment((0.2, 0.2, np.pi / 2), (0.3, 0.2, np.pi / 2)),
)


def test_advance_segment_keeps_a_segment_until_its_end_is_near_or_passed():
    assert advance_segment(np.array([0.1, 0.01, 0.0]), PATH, 0, 0.05, 0.01)[0] == 0
    # Within the tolerance of the end (but short of it): the next segment.
    assert advance_segment(np.array([0.192, 0.0, 0.0]), PATH, 0, 0.05, 0.01)[0] == 1
    assert advance_segment(np.array([0.185, 0.0, 0.0]), PATH, 0, 0.05, 0.01)[0] == 0
    # Projecting past the end, however far to the side.
    assert advance_segment(np.array([0.25, -0.05, 0.0]), PATH, 0, 0.05, 0.01)[0] == 1
    # Several at once, and never past the last one.
    assert advance_segment(np.array([0.4, 0.2, np.pi / 2]), PATH, 0, 0.05, 0.01)[0] == 2
    assert advance_segment(np.array([0.4, 0.2, np.pi / 2]), PATH, 2, 0.05, 0.01)[0] == 2


def test_advance_segment_weights_rotation_by_the_callers_weight():
    # At the corner in position but a quarter turn short of the second end:
    pose = np.array([0.2, 0.2, 0.0])
    assert advance_segment(pose, PATH, 1, 0.0, 0.01)[0] == 2
    assert advance_segment(pose, PATH, 1, 0.05, 0.01)[0] == 1


def test_advance_segment_aligns_a_wrapped_angle_unless_told_not_to():
    pose = np.array([0.2, 0.15, np.pi / 2 - 2 * np.pi])  # near the corner, a turn off
    index, aligned = advance_segment(pose, PATH, 1, 0.05, 0.01)
    assert index == 1
    assert aligned[2] == pytest.approx(np.pi / 2, abs=1e-12)
    np.testing.assert_array_equal(aligned[:2], pose[:2])
    index, same = advance_segment(PATH[1].end, PATH, 1, 0.05, 0.01, align=False)
    assert index == 2 and same.tolist() == list(PATH[1].end)
