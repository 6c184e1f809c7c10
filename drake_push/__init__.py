"""drake_push: pushing a polygonal part to a goal among obstacles.

An implementation of "Merging Path Planners and Controllers through Local
Context": a grid C-space planner (:mod:`drake_push.planning`), quasi-static
pushing mechanics and controllers, and (on Drake) the simulated world.

Entry points for notebooks and scripts:

- :func:`load_scenario` reads a scenario file (``docs/scenario-format.md``),
  with dotted-key overrides (``overrides=["noise.position=0.005"]``);
  :func:`with_overrides` changes settings of a loaded one the same way.
- :func:`plan` plans a collision-free path for it.
- :func:`make_diagram` builds the Drake system (world, planner, context
  sensor, switching controller, push executor) for it.
- :func:`run_episode` runs one pushing episode in that system.

The planning and mechanics layers are pure numpy; importing this package does
not import pydrake.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for type checkers and readers; at run time, loaded on first use
    from drake_push.planning.planner import plan
    from drake_push.scenario import (
        Scenario,
        ScenarioError,
        load_scenario,
        scenario_from_dict,
        with_overrides,
    )
    from drake_push.sim.diagram import make_diagram
    from drake_push.sim.episode import run_episode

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

#: Where each name is defined. Every one is loaded on first use (PEP 562),
#: so importing the package costs nothing: loading a scenario does not pay
#: for compiling the search, nor for pydrake (about a second), and the
#: ``drake-push`` command starts its own work, and its Ctrl-C handling, at
#: once (:mod:`drake_push.entry`).
_HOMES = {
    "Scenario": "drake_push.scenario",
    "ScenarioError": "drake_push.scenario",
    "load_scenario": "drake_push.scenario",
    "scenario_from_dict": "drake_push.scenario",
    "with_overrides": "drake_push.scenario",
    "plan": "drake_push.planning.planner",
    "make_diagram": "drake_push.sim.diagram",
    "run_episode": "drake_push.sim.episode",
}


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'drake_push' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
