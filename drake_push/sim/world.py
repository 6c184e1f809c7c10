"""The simulated world: a ``MultibodyPlant`` built from a scenario, every
contact pair hydroelastic.

What is in it (world frame ``W``: the table's top face is ``z = 0``):

* **Table**: a compliant hydroelastic box under the scenario's ``bounds``
  (a box, not a ``HalfSpace``: a rigid face lying on a compliant half space
  aborted Drake, see ``docs/drake-notes.md``).
* **Rims**: compliant boxes just outside the bounds, so a part pushed
  against a table edge meets a wall, as the scenario format says.
* **Obstacles**: each polygon's convex pieces extruded to
  ``physics.obstacle_height``, compliant, welded to the world. With
  scheduled ``changes:`` every polygon an obstacle ever takes is registered
  (Drake cannot add geometry after ``Finalize``); only those of the first
  world have proximity roles, and a change moves them
  (:meth:`World.set_obstacles`). Every version keeps its illustration role,
  so that a Meshcat recording holds them all: the runner shows only those
  in force (:func:`drake_push.sim.episode.show_obstacles`).
* **Part** (body ``part``, model instance ``part``): a free rigid body whose
  frame is the scenario's object frame, its polygon's convex pieces
  extruded to the object's height, mass and inertia of the uniform prism.
  It rests either on **three stiff feet** (rigid spheres under the part at
  positions drawn from the episode's seed: a physical stand-in for the
  paper's randomly varying three-point pressure distribution; static load
  shares equal the centre of mass's barycentric weights) or, with
  ``physics.supports: uniform``, on its own finely triangulated bottom face
  (a rigid box face is meshed with a few large triangles and acts like
  about four point supports; a fine mesh gives uniform pressure).
* **Pusher** (model instance ``pusher``): a compliant vertical cylinder on
  three prismatic joints ``pusher_x``, ``pusher_y``, ``pusher_z`` with the
  plant's own PD actuation (fed ``[q_d; v_d]`` on the instance's desired
  state port), gravity off, so it can lift clear of the part and lower
  again to push low on its side.

This module imports pydrake; the pure layers do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    CollisionFilterDeclaration,
    GeometrySet,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    Convex,
    Cylinder,
    GeometryId,
    InMemoryMesh,
    MakePhongIllustrationProperties,
    Mesh,
    ProximityProperties,
    Role,
    RoleAssign,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import (
    ModelInstanceIndex,
    PdControllerGains,
    PrismaticJoint,
    RigidBody,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.framework import DiagramBuilder

from drake_push.mechanics.supports import SupportDistribution
from drake_push.planning.cspace import erode_convex
from drake_push.polygon import Polygon
from drake_push.scenario import Obstacle, Scenario, ScenarioError
from drake_push.sim.config import plant_config
from drake_push.world_changes import obstacle_versions, world_states

#: Colours of the scene (Meshcat).
PART_COLOUR = np.array([0.85, 0.45, 0.15, 1.0])
OBSTACLE_COLOUR = np.array([0.35, 0.38, 0.45, 1.0])
TABLE_COLOUR = np.array([0.86, 0.84, 0.78, 1.0])
RIM_COLOUR = np.array([0.55, 0.5, 0.42, 1.0])
PUSHER_COLOUR = np.array([0.2, 0.45, 0.8, 1.0])
FOOT_COLOUR = np.array([0.1, 0.1, 0.1, 1.0])

#: Pusher PD gains (``docs/drake-notes.md``: stable at 5-10 ms steps
#: with the plant's implicit PD; an explicit PD system was not).
PUSHER_GAINS = PdControllerGains(p=2000.0, d=80.0)
#: Without ``pusher.max_force``, the x, y joints' effort limit is this many
#: times the force that slides the part on the table (``mu m g``): 5.9 N
#: for the default 0.2 kg part at mu 0.3. See :func:`pusher_max_force`.
PUSHER_FORCE_FACTOR = 10.0
#: Effort limit (N) of the z joint: a lowering pusher that meets something
#: presses with at most about a part's weight.
PUSHER_LIFT_EFFORT_LIMIT = 2.0
GRAVITY = 9.81
#: Rim wall height and thickness (m); the pusher works inside or above them.
RIM_HEIGHT = 0.02
RIM_THICKNESS = 0.02
#: Height (m) of the pusher's colliding tip, from the rod's bottom.
PUSHER_TIP_LENGTH = 0.008
#: Uniform support: the base slabs' thickness and inset from the sides (m).
BASE_THICKNESS = 0.001
BASE_INSET = 0.001
#: A hydroelastic foot's mesh resolution hint, as a fraction of its radius.
FOOT_RESOLUTION = 0.5
#: The pusher tip's mesh resolution hint, as a fraction of its radius.
PUSHER_RESOLUTION = 0.5
#: How far (m) a point-contact foot sinks into the table under its share
#: of the part's weight (:func:`foot_stiffness`).
FOOT_SINK = 1e-4
#: The part starts this far above its resting height (a face exactly on a
#: compliant surface at t = 0 aborted Drake).
START_CLEARANCE = 1e-5


@dataclass(frozen=True)
class World:
    """Handles into the plant that the systems and the runner need."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    part: ModelInstanceIndex
    pusher: ModelInstanceIndex
    part_body: RigidBody
    #: Height of the part frame's origin above the table (its bottom face).
    part_z: float
    #: Pusher joint positions are table-frame ``(x, y, z)`` of the rod's bottom centre.
    pusher_rod_length: float
    #: The support feet, part frame, of the first (active at start) set
    #: (``None`` for uniform support).
    feet: SupportDistribution | None
    #: Every set of feet registered (one unless supports are re-sampled
    #: during a run); only the active set has a proximity role.
    feet_sets: tuple[SupportDistribution, ...] = ()
    #: Per set, the feet's collision and visual geometry ids.
    foot_collision_ids: tuple[tuple[GeometryId, ...], ...] = ()
    foot_visual_ids: tuple[tuple[GeometryId, ...], ...] = ()
    foot_properties: ProximityProperties | None = None
    #: Every obstacle polygon registered (the first world's and every one a
    #: scheduled change moves or adds), with its collision and visual
    #: geometry ids; only the world's current obstacles have roles.
    obstacle_geometry: tuple[tuple[Obstacle, tuple[GeometryId, ...], tuple[GeometryId, ...]], ...] = ()
    obstacle_properties: ProximityProperties | None = None
    #: The rims', obstacles' and pusher's collision geometry: the feet never
    #: meet them (:meth:`filter_feet`).
    walls: tuple[GeometryId, ...] = ()

    def filter_feet(self, root_context=None) -> None:
        """Keeps the feet from touching anything but the table, in the model
        (``root_context`` None) or in ``root_context``. A foot is the
        paper's point of support under the part, not a body of its own; a
        sphere on a foot drawn near the part's edge pokes out of the part's
        side (by up to the foot's radius) and met a slot's mouth or the
        pusher before the part did. A role given back in a context drops its
        filters, so every role change calls this again."""
        if not self.feet_sets or not self.walls:
            return
        feet = GeometrySet([gid for ids in self.foot_collision_ids for gid in ids])
        declaration = CollisionFilterDeclaration().ExcludeBetween(feet, GeometrySet(list(self.walls)))
        if root_context is None:
            self.scene_graph.collision_filter_manager().Apply(declaration)
        else:
            context = self.scene_graph.GetMyMutableContextFromRoot(root_context)
            self.scene_graph.collision_filter_manager(context).Apply(declaration)

    def start_transform(self, pose: np.ndarray) -> RigidTransform:
        """``X_WP`` of the part released at planar ``pose``: its resting height
        plus :data:`START_CLEARANCE`, as episodes and trials start it."""
        return part_pose_transform(pose, self.part_z + START_CLEARANCE)

    def set_obstacles(self, root_context, old: Sequence[Obstacle], new: Sequence[Obstacle]) -> None:
        """Makes ``new`` the world's obstacles instead of ``old``, in
        ``root_context`` only (the model keeps the first world's): those
        leaving lose their proximity role, those arriving gain it. An
        obstacle in both keeps its role (and its contact geometry).

        Raises:
            KeyError: an obstacle of ``old`` or ``new`` was not registered
                (it is not in any world of the scenario's schedule).
        """
        geometry = {obstacle: collision for obstacle, collision, _ in self.obstacle_geometry}
        leaving = [o for o in old if o not in new]
        arriving = [o for o in new if o not in old]
        for obstacle in leaving + arriving:
            if obstacle not in geometry:
                raise KeyError(f"obstacle {obstacle.name!r} at {obstacle.polygon} is not in this world")
        scene_graph = self.scene_graph
        context = scene_graph.GetMyMutableContextFromRoot(root_context)
        source = self.plant.get_source_id()
        for obstacle in leaving:
            for gid in geometry[obstacle]:
                scene_graph.RemoveRole(context, source, gid, Role.kProximity)
        for obstacle in arriving:
            for gid in geometry[obstacle]:
                scene_graph.AssignRole(
                    context, source, gid, self.obstacle_properties, RoleAssign.kNew
                )
        self.filter_feet(root_context)

    def obstacle_visual_names(self, obstacle: Obstacle) -> tuple[str, ...]:
        """The names of ``obstacle``'s visual geometries (a Meshcat path's
        last part)."""
        for placed, _, visual in self.obstacle_geometry:
            if placed == obstacle:
                inspector = self.scene_graph.model_inspector()
                return tuple(inspector.GetName(gid) for gid in visual)
        raise KeyError(f"obstacle {obstacle.name!r} at {obstacle.polygon} is not in this world")

    def set_active_feet(self, root_context, new: int, old: int) -> None:
        """Makes feet set ``new`` the part's support instead of set ``old``,
        in ``root_context`` only (the model keeps set 0): the old feet lose
        their proximity and illustration roles, the new ones gain them."""
        if new == old:
            return
        scene_graph = self.scene_graph
        context = scene_graph.GetMyMutableContextFromRoot(root_context)
        source = self.plant.get_source_id()
        for gid in self.foot_collision_ids[old]:
            scene_graph.RemoveRole(context, source, gid, Role.kProximity)
        for gid in self.foot_visual_ids[old]:
            scene_graph.RemoveRole(context, source, gid, Role.kIllustration)
        for gid in self.foot_collision_ids[new]:
            scene_graph.AssignRole(context, source, gid, self.foot_properties, RoleAssign.kNew)
        for gid in self.foot_visual_ids[new]:
            scene_graph.AssignRole(
                context, source, gid, MakePhongIllustrationProperties(FOOT_COLOUR), RoleAssign.kNew
            )
        self.filter_feet(root_context)


def prism_inertia(polygon: Polygon, height: float, mass: float) -> SpatialInertia:
    """Spatial inertia about the part frame's origin of a uniform prism over
    ``polygon`` from ``z = 0`` to ``height``."""
    v = polygon.vertices
    w = np.roll(v, -1, axis=0)
    cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
    area = cross.sum() / 2.0
    # Second moments of area about the frame's origin (standard polygon sums).
    sxx = (cross * (v[:, 0] ** 2 + v[:, 0] * w[:, 0] + w[:, 0] ** 2)).sum() / 12.0
    syy = (cross * (v[:, 1] ** 2 + v[:, 1] * w[:, 1] + w[:, 1] ** 2)).sum() / 12.0
    sxy = (
        cross
        * (v[:, 0] * w[:, 1] + 2 * v[:, 0] * v[:, 1] + 2 * w[:, 0] * w[:, 1] + w[:, 0] * v[:, 1])
    ).sum() / 24.0
    c = polygon.centroid
    # Per unit mass, about the centre of mass.
    ixx_a, iyy_a, ixy_a = sxx / area - c[0] ** 2, syy / area - c[1] ** 2, sxy / area - c[0] * c[1]
    z2 = height**2 / 12.0
    about_com = RotationalInertia(
        mass * (iyy_a + z2), mass * (ixx_a + z2), mass * (ixx_a + iyy_a), -mass * ixy_a, 0.0, 0.0
    )
    p_com = np.array([c[0], c[1], height / 2.0])
    return SpatialInertia.MakeFromCentralInertia(mass, p_com, about_com)


def prism_obj(piece: np.ndarray, z0: float, z1: float, bottom_grid: float | None = None) -> str:
    """An OBJ text of a convex prism over ``piece`` (CCW, ``(N, 2)``) from
    ``z0`` to ``z1``. With ``bottom_grid`` the bottom face is triangulated
    finely (about that edge length), so hydroelastic pressure on it is
    nearly uniform."""
    n = len(piece)
    vertices = [(x, y, z0) for x, y in piece] + [(x, y, z1) for x, y in piece]
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, n + j), (i, n + j, n + i)]
    faces += [(n, n + i, n + i + 1) for i in range(1, n - 1)]  # top, CCW seen from above
    if bottom_grid is None:
        faces += [(0, i + 1, i) for i in range(1, n - 1)]
    else:
        # A fan of rings: each triangle (centre, v_i, v_i+1) subdivided into
        # m^2 triangles, m chosen from the longest edge.
        centre = piece.mean(axis=0)
        m = max(1, int(np.ceil(np.linalg.norm(piece - centre, axis=1).max() / bottom_grid)))
        index: dict[tuple, int] = {}

        def vertex(i: int, a: int, b: int) -> int:
            # Point with barycentric (m - a - b, a, b)/m on (centre, v_i, v_i+1).
            if a == 0 and b == 0:
                key = ("c",)
            elif a + b == m and a == 0:
                key = ("v", (i + 1) % n, 0)
            elif a + b == m and b == 0:
                key = ("v", i, 0)
            elif b == 0:
                key = ("r", i, a)  # on the spoke to v_i
            elif a == 0:
                key = ("r", (i + 1) % n, b)
            else:
                key = ("t", i, a, b)
            if key not in index:
                p = ((m - a - b) * centre + a * piece[i] + b * piece[(i + 1) % n]) / m
                index[key] = len(vertices)
                vertices.append((p[0], p[1], z0))
            return index[key]

        for i in range(n):
            for a in range(m):
                for b in range(m - a):
                    # Bottom faces point down: clockwise seen from above.
                    faces.append((vertex(i, a, b), vertex(i, a, b + 1), vertex(i, a + 1, b)))
                    if a + b + 2 <= m:
                        faces.append(
                            (vertex(i, a + 1, b), vertex(i, a, b + 1), vertex(i, a + 1, b + 1))
                        )
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _mesh_data(text: str, name: str) -> InMemoryMesh:
    return InMemoryMesh(mesh_file=MemoryFile(text, ".obj", name))


def _partner_friction(own: float, pair: float, what: str, source: str) -> float:
    """The coefficient ``b`` with Drake's combination ``2ab/(a+b) == pair``."""
    if pair >= 2 * own:
        raise ScenarioError(
            f"{source}: physics.friction.{what}: {pair} cannot be reached with the part's own "
            f"coefficient {own} (Drake combines coefficients harmonically; the pair value "
            "must be below twice the part's pusher_part coefficient)"
        )
    return pair * own / (2 * own - pair)


def _proximity(
    friction: float, modulus: float | None, dissipation: float, resolution: float
) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=dissipation,
        friction=CoulombFriction(friction, friction),
        properties=props,
    )
    if modulus is None:
        AddRigidHydroelasticProperties(resolution, props)
    else:
        AddCompliantHydroelasticProperties(resolution, modulus, props)
    return props


def _point_proximity(friction: float, dissipation: float, stiffness: float) -> ProximityProperties:
    """Point-contact properties: no hydroelastic ones, so that Drake's
    ``hydroelastic_with_fallback`` model meets this geometry by point pairs."""
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=dissipation,
        point_stiffness=stiffness,
        friction=CoulombFriction(friction, friction),
        properties=props,
    )
    return props


def foot_stiffness(scenario: Scenario) -> float:
    """The stiffness (N/m) of a point-contact foot on the table: a third of
    the part's weight sinks it :data:`FOOT_SINK`, whatever the part weighs,
    so the feet stay as stiff relative to the load as the paper's point
    supports, and the table is as soft as a hydroelastic foot's sink."""
    return scenario.object.mass * GRAVITY / 3.0 / FOOT_SINK


def pusher_max_force(scenario: Scenario) -> float:
    """The most force (N) the pusher presses with in the plane: the x and y
    joints' effort limit.

    ``pusher.max_force`` when the scenario sets it; otherwise
    :data:`PUSHER_FORCE_FACTOR` times the force that slides the part on the
    table, ``mu_part_table * mass * g``. Ten times that is ample for every
    push that moves the part: sliding it along a wall, with the push at
    ``a`` from the wall into it, takes ``mu m g / (cos a - mu_wall sin a)``,
    1.6 ``mu m g`` at 45 degrees and mu 0.3. It is also what keeps a part
    flat when it is pinned: pressed against a wall with force ``F``, the
    wall's friction pulls the part's side up with up to ``mu_wall F``, and at
    a fixed 50 N (the limit before) that was 7.6 times the weight of the
    default part, which rode up rims and tipped over in corners. At the
    default limit it is 0.9 of the weight. A heavier or grippier part gets
    a proportionally stronger pusher, so no part is too heavy to push.
    """
    if scenario.pusher.max_force is not None:
        return float(scenario.pusher.max_force)
    pushed = scenario.object
    return PUSHER_FORCE_FACTOR * scenario.physics.friction.part_table * pushed.mass * GRAVITY


def add_world(
    builder: DiagramBuilder,
    scenario: Scenario,
    feet: SupportDistribution | Sequence[SupportDistribution] | None,
) -> World:
    """Adds the plant and scene graph of ``scenario`` to ``builder``.

    Args:
        builder: the diagram builder.
        scenario: the task and its ``physics`` and ``pusher`` settings.
        feet: the three support points (part frame) for three-point support,
            or several such sets (the first is active; see
            :meth:`World.set_active_feet`), or ``None`` for
            ``physics.supports: uniform``.
    """
    physics = scenario.physics
    config = plant_config(scenario)  # Drake reads physics.plant over our defaults
    try:
        plant, scene_graph = AddMultibodyPlant(config, builder)
    except (TypeError, ValueError, RuntimeError) as error:
        raise ScenarioError(f"{scenario.source}: physics.plant: {error}") from None
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    friction = physics.friction
    moduli = physics.hydroelastic_modulus
    dissipation = physics.dissipation
    # Per-geometry coefficients that give the stated pair values.
    mu_part = friction.pusher_part
    mu_obstacle = _partner_friction(
        mu_part, friction.part_obstacle, "part_obstacle", scenario.source
    )
    world_body = plant.world_body()

    xmin, ymin, xmax, ymax = scenario.bounds
    margin = RIM_THICKNESS + 0.02
    size_x, size_y, depth = xmax - xmin + 2 * margin, ymax - ymin + 2 * margin, 0.04
    centre = RigidTransform([(xmin + xmax) / 2, (ymin + ymax) / 2, -depth / 2])
    table_props = _proximity(friction.part_table, moduli.table, dissipation, 0.02)
    if physics.point_feet:
        # Point-contact feet meet the table with half its stiffness and half
        # their own in series (Drake combines k1 k2 / (k1 + k2)).
        table_props.AddProperty("material", "point_contact_stiffness", 2 * foot_stiffness(scenario))
    plant.RegisterCollisionGeometry(
        world_body, centre, Box(size_x, size_y, depth), "table", table_props
    )
    plant.RegisterVisualGeometry(
        world_body, centre, Box(size_x, size_y, depth), "table", TABLE_COLOUR
    )
    rims = {
        "rim_south": ((xmin + xmax) / 2, ymin - RIM_THICKNESS / 2, xmax - xmin + 2 * RIM_THICKNESS, RIM_THICKNESS),
        "rim_north": ((xmin + xmax) / 2, ymax + RIM_THICKNESS / 2, xmax - xmin + 2 * RIM_THICKNESS, RIM_THICKNESS),
        "rim_west": (xmin - RIM_THICKNESS / 2, (ymin + ymax) / 2, RIM_THICKNESS, ymax - ymin),
        "rim_east": (xmax + RIM_THICKNESS / 2, (ymin + ymax) / 2, RIM_THICKNESS, ymax - ymin),
    }  # fmt: skip
    obstacle_props = _proximity(mu_obstacle, moduli.obstacles, dissipation, 0.01)
    walls: list[GeometryId] = []  # what the feet never touch: rims, obstacles, the pusher
    for name, (cx, cy, sx, sy) in rims.items():
        X = RigidTransform([cx, cy, RIM_HEIGHT / 2])
        walls.append(plant.RegisterCollisionGeometry(
            world_body, X, Box(sx, sy, RIM_HEIGHT), name, obstacle_props
        ))  # fmt: skip
        plant.RegisterVisualGeometry(world_body, X, Box(sx, sy, RIM_HEIGHT), name, RIM_COLOUR)
    obstacle_geometry = []
    taken: dict[str, int] = {}
    for obstacle in obstacle_versions(scenario):
        # A name's first polygon keeps the plain geometry names; the others
        # (an obstacle moved, or added later) are numbered versions.
        version = taken.get(obstacle.name, 0)
        taken[obstacle.name] = version + 1
        prefix = obstacle.name if version == 0 else f"{obstacle.name}_v{version}"
        collision, visual = [], []
        for k, piece in enumerate(obstacle.polygon.convex_pieces):
            name = f"{prefix}_{k}"
            shape = Convex(_mesh_data(prism_obj(piece, 0.0, physics.obstacle_height), name))
            collision.append(plant.RegisterCollisionGeometry(
                world_body, RigidTransform(), shape, name, obstacle_props
            ))  # fmt: skip
            visual.append(
                plant.RegisterVisualGeometry(world_body, RigidTransform(), shape, name, OBSTACLE_COLOUR)
            )
        obstacle_geometry.append((obstacle, tuple(collision), tuple(visual)))
        walls += collision

    part = plant.AddModelInstance("part")
    pushed = scenario.object
    body = plant.AddRigidBody(
        "part", part, prism_inertia(pushed.polygon, pushed.height, pushed.mass)
    )
    part_props = _proximity(mu_part, None, dissipation, 0.005)
    uniform = feet is None
    part_z = 0.0 if uniform else 2 * physics.foot_radius
    # With uniform support the part stands on thin base slabs with a finely
    # triangulated bottom (a coarse rigid face acts like a few point
    # supports), inset so that only the sides above them meet the pusher,
    # obstacles and rims: each surface then has its own pair's friction.
    side_bottom = BASE_THICKNESS if uniform else 0.0
    if uniform:
        base_props = _proximity(friction.part_table, None, dissipation, 0.005)
        for k, piece in enumerate(pushed.polygon.convex_pieces):
            inset = erode_convex(piece, BASE_INSET)
            if inset is None:
                continue
            name = f"part_base_{k}"
            shape = Mesh(_mesh_data(prism_obj(inset, 0.0, BASE_THICKNESS, 0.004), name))
            plant.RegisterCollisionGeometry(body, RigidTransform(), shape, name, base_props)
    for k, piece in enumerate(pushed.polygon.convex_pieces):
        name = f"part_{k}"
        shape = Convex(_mesh_data(prism_obj(piece, side_bottom, pushed.height), name))
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, name, part_props)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, name, PART_COLOUR)
    feet_sets: tuple[SupportDistribution, ...] = ()
    collision_ids: list[tuple[GeometryId, ...]] = []
    visual_ids: list[tuple[GeometryId, ...]] = []
    foot_props = None
    if not uniform:
        feet_sets = (feet,) if isinstance(feet, SupportDistribution) else tuple(feet)
        feet = feet_sets[0]
        if physics.point_feet:
            foot_props = _point_proximity(
                friction.part_table, dissipation, 2 * foot_stiffness(scenario)
            )
        else:
            foot_props = _proximity(
                friction.part_table, None, dissipation, physics.foot_radius * FOOT_RESOLUTION
            )
        for s, feet_set in enumerate(feet_sets):
            collision, visual = [], []
            for k, (x, y) in enumerate(feet_set.points):
                # Sphere centres on the bottom face: each foot stands
                # foot_radius proud of it.
                X = RigidTransform([x, y, 0.0])
                shape = Sphere(physics.foot_radius)
                name = f"foot_{k}" if s == 0 else f"foot_{k}_set_{s}"
                collision.append(plant.RegisterCollisionGeometry(body, X, shape, name, foot_props))
                visual.append(plant.RegisterVisualGeometry(body, X, shape, name, FOOT_COLOUR))
            collision_ids.append(tuple(collision))
            visual_ids.append(tuple(visual))
        part_z = physics.foot_radius

    pusher = plant.AddModelInstance("pusher")
    radius = scenario.pusher.radius
    length = 0.12
    inertia = SpatialInertia.SolidCylinderWithMass(0.1, radius, length, [0, 0, 1])
    carriage_x = plant.AddRigidBody(
        "carriage_x", pusher, SpatialInertia.SolidSphereWithMass(0.1, 0.01)
    )
    carriage_y = plant.AddRigidBody(
        "carriage_y", pusher, SpatialInertia.SolidSphereWithMass(0.1, 0.01)
    )
    rod = plant.AddRigidBody("rod", pusher, inertia)
    joints = [
        PrismaticJoint("pusher_x", world_body.body_frame(), carriage_x.body_frame(), [1, 0, 0]),
        PrismaticJoint("pusher_y", carriage_x.body_frame(), carriage_y.body_frame(), [0, 1, 0]),
        PrismaticJoint("pusher_z", carriage_y.body_frame(), rod.body_frame(), [0, 0, 1]),
    ]
    max_force = pusher_max_force(scenario)
    for joint in joints:
        joint = plant.AddJoint(joint)
        limit = PUSHER_LIFT_EFFORT_LIMIT if joint.name() == "pusher_z" else max_force
        actuator = plant.AddJointActuator(joint.name(), joint, limit)
        actuator.set_controller_gains(PUSHER_GAINS)
    # The rod's frame is its bottom centre; a cylinder's own frame is its
    # middle. Only the rod's tip collides: pushing with the whole rod would
    # spread the contact up the part's side and tip it over its feet.
    X_rod_cylinder = RigidTransform([0, 0, length / 2])
    X_rod_tip = RigidTransform([0, 0, PUSHER_TIP_LENGTH / 2])
    pusher_props = _proximity(mu_part, moduli.pusher, dissipation, radius * PUSHER_RESOLUTION)
    walls.append(plant.RegisterCollisionGeometry(
        rod, X_rod_tip, Cylinder(radius, PUSHER_TIP_LENGTH), "rod", pusher_props
    ))  # fmt: skip
    plant.RegisterVisualGeometry(
        rod, X_rod_cylinder, Cylinder(radius, length), "rod", PUSHER_COLOUR
    )
    plant.set_gravity_enabled(pusher, False)
    plant.Finalize()
    # Only the first set of feet touches the table at the start.
    source = plant.get_source_id()
    for s in range(1, len(feet_sets)):
        for gid in collision_ids[s]:
            scene_graph.RemoveRole(source, gid, Role.kProximity)
        for gid in visual_ids[s]:
            scene_graph.RemoveRole(source, gid, Role.kIllustration)
            scene_graph.RemoveRole(source, gid, Role.kPerception)
    # Only the first world's obstacles (the file's, after any change due at
    # the start) are there at the start.
    first = world_states(scenario)[0].obstacles
    for obstacle, collision, visual in obstacle_geometry:
        if obstacle in first:
            continue
        for gid in collision:
            scene_graph.RemoveRole(source, gid, Role.kProximity)
        for gid in visual:
            scene_graph.RemoveRole(source, gid, Role.kPerception)
    world = World(
        plant, scene_graph, part, pusher, body, part_z, length, feet, feet_sets,
        tuple(collision_ids), tuple(visual_ids), foot_props, tuple(obstacle_geometry),
        obstacle_props, tuple(walls),
    )  # fmt: skip
    world.filter_feet()
    return world


def part_pose_transform(pose: np.ndarray, part_z: float) -> RigidTransform:
    """The part body's pose in the world for a planar pose ``(x, y, theta)``."""
    return RigidTransform(RollPitchYaw(0.0, 0.0, float(pose[2])), [pose[0], pose[1], part_z])


def tilt(X_WP: RigidTransform) -> float:
    """Angle (rad) between the part's z axis and the world's: 0 while it
    rests flat on its supports."""
    R_WP = X_WP.rotation().matrix()
    return float(np.arccos(np.clip(R_WP[2, 2], -1.0, 1.0)))


def planar_pose(X_WP: RigidTransform) -> np.ndarray:
    """``(x, y, theta)`` of a body pose (theta: the yaw of its x axis)."""
    R = X_WP.rotation().matrix()
    p = X_WP.translation()
    return np.array([p[0], p[1], np.arctan2(R[1, 0], R[0, 0])])
