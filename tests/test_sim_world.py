"""The simulated world (drake_push.sim.world): the part's mass properties,
the three feet's static load shares, strictly hydroelastic contact, a part
that rests when nobody pushes it, and the friction pairs Drake ends up with.

Oracles: Drake's own solid-box inertias for a part made of rectangles,
shapely's centroid, a hand-solved barycentric system for the load shares,
and Drake's ``CalcContactFrictionFromSurfaceProperties`` for the pairs.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from pydrake.geometry import HydroelasticContactRepresentation
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import (
    CalcContactFrictionFromSurfaceProperties,
    ContactModel,
    DiscreteContactApproximation,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import CalcSpatialInertia, SpatialInertia
from pydrake.systems.analysis import ExtractSimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource
from shapely.geometry import Polygon as ShapelyPolygon

from drake_push.mechanics.supports import sample_feet
from drake_push.polygon import Polygon, rotation
from drake_push.scenario import (
    _PLANT_CHOICES,
    PLANT_CONFIG_FIELDS,
    SIMULATOR_CONFIG_FIELDS,
    Scenario,
    ScenarioError,
    scenario_from_dict,
)
from drake_push.sim.config import apply_simulator_config, plant_config
from drake_push.sim.diagram import make_diagram
from drake_push.sim.world import (
    PUSHER_LIFT_EFFORT_LIMIT,
    START_CLEARANCE,
    add_world,
    part_pose_transform,
    planar_pose,
    prism_inertia,
    pusher_max_force,
    tilt,
)

from .conftest import ROOT

SCENARIOS = ROOT / "scenarios"
GRAVITY = 9.81

#: The paper's L as two disjoint rectangles ``(x0, x1, y0, y1)``, in the
#: frame of its vertex list (corner at the origin).
L_VERTICES = [[0.0, 0.0], [0.10, 0.0], [0.10, 0.03], [0.03, 0.03], [0.03, 0.08], [0.0, 0.08]]
L_RECTANGLES = [(0.0, 0.10, 0.0, 0.03), (0.0, 0.03, 0.03, 0.08)]


def scenario_variant(name: str, **sections) -> Scenario:
    """Scenario file ``name`` with top-level sections replaced (deep-copied)."""
    data = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    data.update(copy.deepcopy(sections))
    return scenario_from_dict(data, f"{name}_variant.yaml")


def build_world(scenario, seed: int = 0):
    builder = DiagramBuilder()
    feet = None if scenario.physics.supports == "uniform" else sample_feet(scenario.part, seed)
    world = add_world(builder, scenario, feet)
    return world, builder.Build()


def boxes_inertia(
    rectangles, height: float, mass: float, offset=(0.0, 0.0), angle: float = 0.0
) -> np.ndarray:
    """6x6 spatial inertia about the origin of prisms over disjoint
    rectangles (mass shared by area), each moved by ``offset`` then turned
    by ``angle`` about the origin: Drake's solid boxes, shifted and summed
    (spatial inertias about one point in one frame add)."""
    areas = np.array([(x1 - x0) * (y1 - y0) for x0, x1, y0, y1 in rectangles])
    R = RotationMatrix.MakeZRotation(angle)
    total = np.zeros((6, 6))
    for (x0, x1, y0, y1), area in zip(rectangles, areas):
        box = SpatialInertia.SolidBoxWithMass(mass * area / areas.sum(), x1 - x0, y1 - y0, height)
        centre = np.array([(x0 + x1) / 2 + offset[0], (y0 + y1) / 2 + offset[1], height / 2])
        p_OC = R.matrix() @ centre
        # Shift(p_CO) moves the about-point from the box centre C to O.
        total += box.ReExpress(R).Shift(-p_OC).CopyToFullMatrix6()
    return total


# --- Mass properties -------------------------------------------------------


@pytest.mark.parametrize(
    "offset, angle",
    [((0.0, 0.0), 0.0), ((-0.037, 0.021), 0.0), ((0.02, -0.05), 0.7), ((0.11, 0.04), -2.3)],
    ids=["corner_frame", "off_centre", "off_centre_turned", "far_frame_turned"],
)
def test_prism_inertia_of_a_non_convex_part_matches_drakes_solid_boxes(offset, angle):
    """An L whose frame is away from its centre of mass (and turned): the
    polygon formula equals two of Drake's solid boxes, shifted and summed."""
    height, mass = 0.03, 0.2
    vertices = (np.array(L_VERTICES) + offset) @ rotation(angle).T
    polygon = Polygon(vertices)
    assert not polygon.is_convex
    ours = prism_inertia(polygon, height, mass)
    oracle = boxes_inertia(L_RECTANGLES, height, mass, offset, angle)
    assert ours.get_mass() == pytest.approx(mass, rel=1e-12)
    # 6x6 spatial inertia about the part frame's origin: rotational entries
    # ~1e-4 kg m^2, so 1e-12 is a relative error of about 1e-8.
    np.testing.assert_allclose(ours.CopyToFullMatrix6(), oracle, atol=1e-12)
    # The centre of mass is shapely's area centroid, half-way up.
    centroid = ShapelyPolygon(vertices).centroid
    np.testing.assert_allclose(ours.get_com(), [centroid.x, centroid.y, height / 2], atol=1e-12)


@pytest.mark.parametrize("supports", ["three_point", "uniform"])
def test_the_plant_part_has_the_prisms_mass_and_inertia(supports):
    scenario = scenario_variant("l_shape_free_a", physics={"supports": supports})
    world, _ = build_world(scenario)
    body = world.part_body
    assert body.default_mass() == pytest.approx(scenario.object.mass, rel=1e-12)
    # shapes.L is the L moved so that its centroid is the frame's origin.
    centroid = ShapelyPolygon(L_VERTICES).centroid
    oracle = boxes_inertia(
        L_RECTANGLES, scenario.object.height, scenario.object.mass, (-centroid.x, -centroid.y)
    )
    np.testing.assert_allclose(body.default_com(), [0.0, 0.0, 0.015], atol=1e-12)
    np.testing.assert_allclose(
        body.default_spatial_inertia().CopyToFullMatrix6(), oracle, atol=1e-12
    )


def test_the_parts_collision_pieces_carry_the_inertia_it_is_given():
    """The convex prisms registered for contact, filled at the part's
    density (Drake integrates each mesh), add up to the body's inertia: the
    geometry that touches is the body that moves."""
    scenario = scenario_variant("clutter_t")  # the T: two convex pieces
    world, diagram = build_world(scenario)
    inspector = world.scene_graph.model_inspector()
    pieces = [
        g
        for g in world.plant.GetCollisionGeometriesForBody(world.part_body)
        if inspector.GetName(g).startswith("part::part_")
    ]
    assert len(pieces) == len(scenario.part.convex_pieces) >= 2
    density = scenario.object.mass / (scenario.part.area * scenario.object.height)
    total = np.zeros((6, 6))
    for g in pieces:
        assert inspector.GetPoseInFrame(g).IsExactlyIdentity()
        total += CalcSpatialInertia(inspector.GetShape(g), density).CopyToFullMatrix6()
    np.testing.assert_allclose(
        total, world.part_body.default_spatial_inertia().CopyToFullMatrix6(), atol=1e-10
    )


# --- Resting on three feet -------------------------------------------------


def settle(scenario, seed: int, duration: float):
    """The part set at its start with the pusher held clear above it, then
    simulated for ``duration``. Returns (world, plant context, X_WP at t=0)."""
    world, diagram = build_world(scenario, seed)
    plant = world.plant
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    X0 = part_pose_transform(scenario.start, world.part_z + START_CLEARANCE)
    plant.SetFreeBodyPose(plant_context, world.part_body, X0)
    lifted = np.array([*scenario.start[:2], world.part_z + scenario.object.height + 0.03])
    plant.SetPositions(plant_context, world.pusher, lifted)
    plant.get_desired_state_input_port(world.pusher).FixValue(
        plant_context, np.concatenate([lifted, np.zeros(3)])
    )
    Simulator(diagram, context).AdvanceTo(duration)
    return world, plant_context, X0


def foot_contacts(world, plant_context) -> list[tuple[str, float]]:
    """``(foot name, normal force N)`` of each contact of the table with the
    feet, point pairs (point-contact feet) or surfaces (hydroelastic feet):
    the only contacts of a resting part."""
    plant = world.plant
    inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
    results = plant.get_contact_results_output_port().Eval(plant_context)
    contacts = []
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        contacts.append(((pair.id_A, pair.id_B), abs(info.contact_force()[2])))
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        contacts.append(((surface.id_M(), surface.id_N()), abs(info.F_Ac_W().translational()[2])))
    out = []
    for ids, force in contacts:
        names = {inspector.GetName(g) for g in ids}
        assert "table" in names, names
        (foot,) = names - {"table"}
        out.append((foot, force))
    if world.plant.get_contact_model() == ContactModel.kHydroelastic:
        assert results.num_point_pair_contacts() == 0
    return out


def foot_loads(world, plant_context) -> np.ndarray:
    """Normal force (N) of the table on each foot of the first set."""
    loads = np.zeros(3)
    for foot, force in foot_contacts(world, plant_context):
        loads[int(foot.removeprefix("part::foot_"))] += force
    return loads


def barycentric_weights(triangle: np.ndarray, point) -> np.ndarray:
    """Solve sum w_i p_i = point, sum w_i = 1."""
    A = np.vstack([np.asarray(triangle).T, np.ones(3)])
    return np.linalg.solve(A, [point[0], point[1], 1.0])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("name", ["l_shape_free_a", "clutter_t", "gap_rotation"])
def test_static_load_shares_are_the_centre_of_mass_barycentric_weights(name, seed):
    scenario = scenario_variant(name)
    world, plant_context, _ = settle(scenario, seed, 0.5)
    loads = foot_loads(world, plant_context)
    # Equilibrium: the feet carry the weight (1 %).
    assert loads.sum() == pytest.approx(scenario.object.mass * GRAVITY, rel=0.01)
    centroid = ShapelyPolygon(scenario.part.vertices).centroid
    expected = barycentric_weights(world.feet.points, (centroid.x, centroid.y))
    assert expected.min() > 0  # the centre of mass is inside the feet's triangle
    np.testing.assert_allclose(loads / loads.sum(), expected, atol=0.02)


@pytest.mark.parametrize("supports", ["three_point", "uniform"])
def test_the_part_rests_when_nobody_pushes(supports):
    """Released a hair above its supports, the part settles and stays: under
    0.5 mm and 1 mrad of planar drift in 1 s, flat within 1 degree (unequally
    loaded feet sink unequally into the compliant table: ~0.4 degree)."""
    scenario = scenario_variant("l_shape_free_a", physics={"supports": supports})
    world, plant_context, X0 = settle(scenario, 0, 1.0)
    X = world.plant.EvalBodyPoseInWorld(plant_context, world.part_body)
    start, end = planar_pose(X0), planar_pose(X)
    assert np.linalg.norm(end[:2] - start[:2]) < 5e-4
    assert abs(end[2] - start[2]) < 1e-3
    assert np.degrees(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1, 1))) < 1.0
    # Settled on its supports: sunk less than 1 mm into the compliant table.
    assert 0.0 < world.part_z - X.translation()[2] < 1e-3
    v = world.plant.EvalBodySpatialVelocityInWorld(plant_context, world.part_body)
    assert np.linalg.norm(v.translational()) < 1e-3  # m/s


def test_swapped_feet_carry_the_part_with_their_own_shares():
    """With several sets of feet (``physics.resample_supports_every``) only
    the active set touches the table: moved to set 2, the load shares are
    set 2's barycentric weights; a reset brings set 0 back."""
    scenario = scenario_variant("l_shape_free_a")
    feet = [sample_feet(scenario.part, 5, index) for index in range(3)]
    builder = DiagramBuilder()
    world = add_world(builder, scenario, feet)
    diagram = builder.Build()
    assert world.feet is feet[0] and len(world.foot_collision_ids) == 3
    plant = world.plant
    context = diagram.CreateDefaultContext()
    world.set_active_feet(context, 2, 0)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(
        plant_context,
        world.part_body,
        part_pose_transform(scenario.start, world.part_z + START_CLEARANCE),
    )
    lifted = np.array([*scenario.start[:2], 0.08])
    plant.SetPositions(plant_context, world.pusher, lifted)
    plant.get_desired_state_input_port(world.pusher).FixValue(
        plant_context, np.concatenate([lifted, np.zeros(3)])
    )
    Simulator(diagram, context).AdvanceTo(0.5)
    loads = np.zeros(3)
    for foot, force in foot_contacts(world, plant_context):  # only set 2 touches
        assert foot.endswith("_set_2"), foot
        loads[int(foot.removeprefix("part::foot_").removesuffix("_set_2"))] += force
    assert loads.sum() == pytest.approx(scenario.object.mass * GRAVITY, rel=0.01)
    expected = barycentric_weights(feet[2].points, (0.0, 0.0))
    np.testing.assert_allclose(loads / loads.sum(), expected, atol=0.02)
    # Set 0's shares are more than twice the tolerance away: they would not match.
    assert np.abs(expected - barycentric_weights(feet[0].points, (0.0, 0.0))).max() > 0.04
    # The model keeps set 0: a default context has it back.
    diagram.SetDefaultContext(context)
    inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
    active = [
        [inspector.GetProximityProperties(g) is not None for g in ids_]
        for ids_ in world.foot_collision_ids
    ]
    assert active == [[True] * 3, [False] * 3, [False] * 3]


# --- Hydroelastic contact while pushing (point pairs only at the feet) ------


@pytest.fixture(
    scope="module",
    params=[("three_point", "point"), ("three_point", "hydroelastic"), ("uniform", "point")],
    ids=["point_feet", "hydroelastic_feet", "uniform"],
)
def first_push(request):
    """Steps a whole pushing diagram until 0.4 s after the pusher first
    touches the part; per step: point pairs and hydroelastic pairs (by
    geometry name), the part's pose."""
    supports, foot_contact = request.param
    scenario = scenario_variant(
        "l_shape_free_a", physics={"supports": supports, "foot_contact": foot_contact}
    )
    handles = make_diagram(scenario, controller="handcoded", seed=0)
    context = handles.create_context()
    plant = handles.world.plant
    plant_context = plant.GetMyContextFromRoot(context)
    simulator = Simulator(handles.diagram, context)
    record = {"times": [], "point_pairs": [], "pairs": [], "poses": [], "first_touch": None}

    def monitor(root_context):
        results = plant.get_contact_results_output_port().Eval(plant_context)
        inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
        pairs = set()
        for i in range(results.num_hydroelastic_contacts()):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            pairs.add(frozenset(inspector.GetName(g) for g in (surface.id_M(), surface.id_N())))
        record["point_pairs"].append({
            frozenset(inspector.GetName(g) for g in (info.point_pair().id_A, info.point_pair().id_B))
            for info in map(results.point_pair_contact_info, range(results.num_point_pair_contacts()))
        })  # fmt: skip
        record["pairs"].append(pairs)
        record["poses"].append(plant.EvalBodyPoseInWorld(plant_context, handles.world.part_body))
        t = root_context.get_time()
        record["times"].append(t)
        touching = any(
            "pusher::rod" in p and any(n.startswith("part::part_") for n in p) for p in pairs
        )
        if touching and record["first_touch"] is None:
            record["first_touch"] = t
        if record["first_touch"] is not None and t > record["first_touch"] + 0.4:
            return EventStatus.ReachedTermination(handles.diagram, "pushed")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(5.0)
    return handles, record


def test_contact_is_hydroelastic_while_pushing_but_at_point_feet(first_push):
    handles, record = first_push
    physics = handles.scenario.physics
    model = handles.world.plant.get_contact_model()
    assert record["first_touch"] is not None, "the pusher never touched the part in 5 s"
    feet = {frozenset({f"part::foot_{k}", "table"}) for k in range(3)}
    # Released 10 um above the table, the part is seen standing on it from the
    # second step on (the first step falls through the clearance, unseen).
    landed = 1.5 * physics.time_step
    if physics.point_feet:
        # Point pairs only where the feet meet the table: all three, every
        # step once landed.
        assert model == ContactModel.kHydroelasticWithFallback
        assert all(p == feet for t, p in zip(record["times"], record["point_pairs"]) if t > landed)
    else:
        assert physics.plant_config["contact_model"] == "hydroelastic"
        assert model == ContactModel.kHydroelastic
        assert all(not p for p in record["point_pairs"])
        assert all(p for t, p in zip(record["times"], record["pairs"]) if t > landed)
    rod_pairs = [q for pairs in record["pairs"] for q in pairs if "pusher::rod" in q]
    # 0.4 s of pushing, hydroelastic throughout; the rod, riding 2 mm above
    # the table, touches only the part.
    assert len(rod_pairs) >= 0.4 / physics.time_step * 0.75
    assert all(next(iter(q - {"pusher::rod"})).startswith("part::part_") for q in rod_pairs)


def test_a_pushed_part_slides_flat_on_the_table(first_push):
    """While in contact, the part moves (the push does something) but stays
    on the table: tilt under 2 degrees, height within 1 mm of resting."""
    handles, record = first_push
    poses = record["poses"]
    rest = poses[record["times"].index(record["first_touch"])]
    end = poses[-1]
    assert np.linalg.norm(end.translation()[:2] - rest.translation()[:2]) > 1e-3
    z = np.array([X.translation()[2] for X in poses[1:]])
    tilt = np.degrees([np.arccos(np.clip(X.rotation().matrix()[2, 2], -1, 1)) for X in poses])
    assert np.abs(z - handles.world.part_z).max() < 1e-3
    assert tilt.max() < 2.0


# --- Friction pairs ---------------------------------------------------------


def pair_friction(inspector, name_a: str, name_b: str) -> float:
    ids = {
        inspector.GetName(g): g
        for g in inspector.GetAllGeometryIds()
        if inspector.GetProximityProperties(g) is not None  # collision, not visual
    }
    a, b = (
        inspector.GetProximityProperties(ids[n]).GetProperty("material", "coulomb_friction")
        for n in (name_a, name_b)
    )
    return CalcContactFrictionFromSurfaceProperties(a, b).dynamic_friction()


FRICTION = {"pusher_part": 0.25, "part_table": 0.45, "part_obstacle": 0.35}


@pytest.mark.parametrize(
    "supports, support_geometry",
    [
        ("three_point", "part::foot_0"),
        # Uniform support: the part stands on thin base slabs with the table's
        # coefficient; its sides (above them) have the pusher's.
        ("uniform", "part::part_base_0"),
    ],
)
def test_each_contact_pair_gets_the_scenarios_friction(supports, support_geometry):
    scenario = scenario_variant(
        "corridor_turns", physics={"supports": supports, "friction": FRICTION}
    )
    world, _ = build_world(scenario)
    inspector = world.scene_graph.model_inspector()
    assert pair_friction(inspector, "pusher::rod", "part::part_0") == pytest.approx(0.25, abs=1e-12)
    assert pair_friction(inspector, "part::part_0", "wall_1_0") == pytest.approx(0.35, abs=1e-12)
    assert pair_friction(inspector, "part::part_1", "rim_east") == pytest.approx(0.35, abs=1e-12)
    assert pair_friction(inspector, support_geometry, "table") == pytest.approx(0.45, abs=1e-12)


@pytest.mark.parametrize("part_obstacle", [0.4, 0.55])
def test_an_unreachable_obstacle_friction_is_a_scenario_error(part_obstacle):
    """Drake combines two coefficients harmonically, so with the part's own
    coefficient 0.2 no obstacle coefficient gives a pair of 0.4 or more."""
    scenario = scenario_variant(
        "corridor_turns", physics={"friction": {"pusher_part": 0.2, "part_obstacle": part_obstacle}}
    )
    with pytest.raises(ScenarioError, match=r"physics\.friction\.part_obstacle"):
        build_world(scenario)
    with pytest.raises(ScenarioError, match="harmonically"):
        make_diagram(scenario, controller="handcoded")


def test_just_below_the_limit_the_obstacle_pair_is_reached():
    scenario = scenario_variant(
        "corridor_turns", physics={"friction": {"pusher_part": 0.2, "part_obstacle": 0.39}}
    )
    world, _ = build_world(scenario)
    inspector = world.scene_graph.model_inspector()
    assert pair_friction(inspector, "part::part_0", "wall_2_0") == pytest.approx(0.39, abs=1e-12)


def test_the_friction_error_names_the_file():
    scenario = scenario_variant(
        "corridor_turns", physics={"friction": {"pusher_part": 0.2, "part_obstacle": 0.5}}
    )
    with pytest.raises(ScenarioError, match="corridor_turns_variant.yaml"):
        build_world(scenario)


# --- physics.plant and run.simulator: Drake's structs, applied by Drake ------------


def test_the_plant_fields_the_loader_accepts_are_drakes_with_drakes_types():
    """A field added to (or removed from) MultibodyPlantConfig is noticed."""
    drake_fields = [f.name for f in MultibodyPlantConfig.__fields__]
    assert set(PLANT_CONFIG_FIELDS) == set(drake_fields)
    defaults = MultibodyPlantConfig()
    for name, kind in PLANT_CONFIG_FIELDS.items():
        assert type(getattr(defaults, name)) is kind, name
    assert set(SIMULATOR_CONFIG_FIELDS) == {f.name for f in SimulatorConfig.__fields__}
    for name, kind in SIMULATOR_CONFIG_FIELDS.items():
        assert type(getattr(SimulatorConfig(), name)) is kind, name


def test_the_built_plant_has_the_projects_settings():
    scenario = scenario_variant("l_shape_free_a")
    assert scenario.physics.plant == ()  # the file sets none
    config = plant_config(scenario)
    assert config.time_step == 0.01
    assert config.discrete_contact_approximation == "lagged"
    # Point-contact feet (the default) need the fallback model.
    assert scenario.physics.foot_contact == "point"
    assert config.contact_model == "hydroelastic_with_fallback"
    # The rest are Drake's own defaults, not copies of them.
    for name in ("penetration_allowance", "stiction_tolerance", "sap_near_rigid_threshold",
                 "contact_surface_representation", "adjacent_bodies_collision_filters",
                 "use_sampled_output_ports"):  # fmt: skip
        assert getattr(config, name) == getattr(MultibodyPlantConfig(), name), name
    builder = DiagramBuilder()
    world = add_world(builder, scenario, sample_feet(scenario.part, 0))
    plant = world.plant
    assert plant.time_step() == 0.01
    assert plant.get_contact_model() == ContactModel.kHydroelasticWithFallback
    assert plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kLagged
    assert plant.get_contact_surface_representation() == HydroelasticContactRepresentation.kPolygon


# --- The pusher's force ------------------------------------------------------


def actuator_limits(scenario) -> dict[str, float]:
    world, _ = build_world(scenario)
    plant = world.plant
    return {
        plant.get_joint_actuator(i).name(): plant.get_joint_actuator(i).effort_limit()
        for i in plant.GetJointActuatorIndices(world.pusher)
    }


def test_the_pusher_presses_with_ten_times_the_force_that_slides_the_part():
    scenario = scenario_variant("l_shape_free_a")
    assert scenario.pusher.max_force is None
    mu, mass = scenario.physics.friction.part_table, scenario.object.mass
    assert pusher_max_force(scenario) == pytest.approx(10 * mu * mass * GRAVITY)
    limits = actuator_limits(scenario)
    assert limits["pusher_x"] == limits["pusher_y"] == pytest.approx(pusher_max_force(scenario))
    assert limits["pusher_z"] == PUSHER_LIFT_EFFORT_LIMIT
    # Pinned against a wall, the wall's friction cannot lift the part's weight.
    assert scenario.physics.friction.part_obstacle * pusher_max_force(scenario) < mass * GRAVITY


def test_a_heavier_or_grippier_part_gets_a_stronger_pusher():
    base = pusher_max_force(scenario_variant("l_shape_free_a"))
    data = yaml.safe_load((SCENARIOS / "l_shape_free_a.yaml").read_text())
    heavy = scenario_from_dict({**data, "object": {**data["object"], "mass": 2.0}}, "heavy.yaml")
    grippy = scenario_variant("l_shape_free_a", physics={"friction": {"part_table": 0.6}})
    assert pusher_max_force(heavy) == pytest.approx(base * 2.0 / 0.2)
    assert pusher_max_force(grippy) == pytest.approx(base * 2)


def test_a_scenarios_max_force_is_the_pushers_limit():
    scenario = scenario_variant("l_shape_free_a", pusher={"max_force": 25.0})
    assert pusher_max_force(scenario) == 25.0
    assert actuator_limits(scenario)["pusher_x"] == 25.0
    # Written out and read back, an unset max_force stays unset.
    from drake_push.scenario import scenario_data

    unset = scenario_variant("l_shape_free_a")
    again = scenario_from_dict(yaml.safe_load(yaml.safe_dump(scenario_data(unset))), "again.yaml")
    assert again.pusher.max_force is None


@pytest.mark.parametrize(
    "value, words", [(0.0, "positive"), (-3.0, "positive"), ("strong", "number"), (1e5, "outside")]
)
def test_a_bad_max_force_is_refused_naming_the_key(value, words):
    with pytest.raises(ScenarioError, match=rf"pusher\.max_force.*{words}"):
        scenario_variant("l_shape_free_a", pusher={"max_force": value})


def test_the_scenarios_plant_fields_go_over_the_defaults():
    scenario = scenario_variant(
        "l_shape_free_a", physics={"plant": {"time_step": 0.002, "penetration_allowance": 0.002}}
    )
    config = plant_config(scenario)
    assert (config.time_step, config.penetration_allowance) == (0.002, 0.002)
    assert config.contact_model == "hydroelastic_with_fallback"  # the point feet's
    world = add_world(DiagramBuilder(), scenario, sample_feet(scenario.part, 0))
    assert world.plant.time_step() == 0.002


@pytest.mark.parametrize(
    "name, value", [(name, value) for name, values in _PLANT_CHOICES.items() for value in values]
)
def test_drake_accepts_every_text_value_the_loader_accepts(name, value):
    # Strict hydroelastic contact needs hydroelastic feet (the loader says so).
    feet = "hydroelastic" if value == "hydroelastic" else "point"
    scenario = scenario_variant(
        "l_shape_free_a", physics={"plant": {name: value}, "foot_contact": feet}
    )
    assert getattr(plant_config(scenario), name) == value


def test_a_simulator_without_settings_is_left_as_built_and_settings_are_applied():
    scenario = scenario_variant("l_shape_free_a")
    simulator = Simulator(ConstantVectorSource([1.0]))
    before = ExtractSimulatorConfig(simulator)
    apply_simulator_config(simulator, scenario)
    assert repr(ExtractSimulatorConfig(simulator)) == repr(before)
    changed = scenario_variant(
        "l_shape_free_a", run={"simulator": {"target_realtime_rate": 2.0, "accuracy": 1e-3}}
    )
    apply_simulator_config(simulator, changed)
    after = ExtractSimulatorConfig(simulator)
    assert (after.target_realtime_rate, after.accuracy) == (2.0, 1e-3)
    assert after.integration_scheme == before.integration_scheme


def test_drake_refuses_an_unknown_integration_scheme_naming_the_key():
    scenario = scenario_variant(
        "l_shape_free_a", run={"simulator": {"integration_scheme": "magic"}}
    )
    with pytest.raises(ScenarioError, match=r"run\.simulator: .*magic"):
        apply_simulator_config(Simulator(ConstantVectorSource([1.0])), scenario)


def test_the_tilt_of_a_pose_is_the_angle_of_its_z_axis():
    assert tilt(part_pose_transform(np.array([0.1, 0.2, 1.0]), 0.01)) == 0.0
    X_WP = RigidTransform(RollPitchYaw(0.1, 0.0, 0.5), [0.0, 0.0, 0.0])
    assert tilt(X_WP) == pytest.approx(0.1)
