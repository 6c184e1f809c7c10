"""The simulated world and the Drake systems of the method.

* :mod:`drake_push.sim.world`: the hydroelastic ``MultibodyPlant`` of a scenario.
* :mod:`drake_push.sim.context_sensor`, :mod:`~drake_push.sim.planner_system`,
  :mod:`~drake_push.sim.switching_controller`,
  :mod:`~drake_push.sim.push_executor`: one ``LeafSystem`` per file.
* :mod:`drake_push.sim.diagram`: :func:`make_diagram`, the one builder.
* :mod:`drake_push.sim.episode`: :func:`run_episode` and sweeps in workers.

This package imports pydrake; the layers below it do not.
"""
