"""drake_push: pushing a polygonal part to a goal among obstacles.

An implementation of "Merging Path Planners and Controllers through Local
Context": a grid C-space planner (:mod:`drake_push.planning`), quasi-static
pushing mechanics and controllers, and (on Drake) the simulated world.

Entry points for notebooks and scripts:

- :func:`load_scenario` reads a scenario file (``../shared/scenario-format.md``),
  with dotted-key overrides (``overrides=["noise.position=0.005"]``);
  :func:`with_overrides` changes settings of a loaded one the same way.
- :func:`plan` plans a collision-free path for it.
- :func:`make_diagram` builds the Drake system (world, planner, context
  sensor, switching controller, push executor) for it.
- :func:`run_episode` runs one pushing episode in that system.

The planning and mechanics layers are pure numpy; importing this package does
not import pydrake.
"""

from drake_push.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    with_overrides,
)

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "make_diagram",
    "plan",
    "run_episode",
    "scenario_from_dict",
    "with_overrides",
]


def __getattr__(name: str):
    # Lazy, so that loading a scenario does not pay for compiling the search.
    if name == "plan":
        from drake_push.planning.planner import plan

        return plan
    # Lazy too: pydrake takes about a second to import.
    if name == "make_diagram":
        from drake_push.sim.diagram import make_diagram

        return make_diagram
    if name == "run_episode":
        from drake_push.sim.episode import run_episode

        return run_episode
    raise AttributeError(f"module 'drake_push' has no attribute {name!r}")
