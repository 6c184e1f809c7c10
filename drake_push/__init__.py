"""drake_push: pushing a polygonal part to a goal among obstacles.

An implementation of "Merging Path Planners and Controllers through Local
Context": a grid C-space planner (:mod:`drake_push.planning`), quasi-static
pushing mechanics and controllers, and (on Drake) the simulated world.

Entry points for notebooks and scripts:

- :func:`load_scenario` reads a scenario file (``../shared/scenario-format.md``).
- :func:`plan` plans a collision-free path for it.

The planning and mechanics layers are pure numpy; importing this package does
not import pydrake.
"""

from drake_push.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict

__all__ = ["Scenario", "ScenarioError", "load_scenario", "scenario_from_dict", "plan"]


def __getattr__(name: str):
    # Lazy, so that loading a scenario does not pay for compiling the search.
    if name == "plan":
        from drake_push.planning.planner import plan

        return plan
    raise AttributeError(f"module 'drake_push' has no attribute {name!r}")
