"""Drake's own config structs, filled and checked by Drake from a scenario.

The pure loader (:mod:`drake_push.scenario`) keeps ``physics.plant`` and
``run.simulator`` as the file gives them (checking their names and value
types); here Drake's ``yaml_load_typed`` reads them into its
``MultibodyPlantConfig`` and ``SimulatorConfig`` over the defaults, as
``manipulation``'s scenarios do, so no field is copied by hand.

This module imports pydrake.
"""

from __future__ import annotations

from typing import Any

import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import (
    ApplySimulatorConfig,
    ExtractSimulatorConfig,
    Simulator,
    SimulatorConfig,
)

from drake_push.scenario import PLANT_CONFIG_DEFAULTS, Scenario, ScenarioError


def default_plant_config() -> MultibodyPlantConfig:
    """Drake's defaults with this project's over them
    (:data:`drake_push.scenario.PLANT_CONFIG_DEFAULTS`: 5 ms steps, the
    lagged approximation, strict hydroelastic contact)."""
    return MultibodyPlantConfig(**PLANT_CONFIG_DEFAULTS)


def _load_typed(schema: type, fields: dict[str, Any], defaults: Any, key: str, source: str):
    try:
        # yaml_load_typed reads YAML text; safe_dump writes floats exactly (repr).
        return yaml_load_typed(schema=schema, data=yaml.safe_dump(fields), defaults=defaults)
    except (TypeError, ValueError, RuntimeError) as error:
        raise ScenarioError(f"{source}: {key}: {error}", key) from None


def plant_config(scenario: Scenario) -> MultibodyPlantConfig:
    """The world's ``MultibodyPlantConfig``: ``physics.plant`` over
    :func:`default_plant_config`.

    Raises:
        ScenarioError: naming ``physics.plant`` when Drake refuses a value.
    """
    fields = scenario.physics.plant_config  # the project's defaults with the file's over them
    return _load_typed(
        MultibodyPlantConfig, fields, MultibodyPlantConfig(), "physics.plant", scenario.source
    )


def simulator_config(simulator: Simulator, scenario: Scenario) -> SimulatorConfig:
    """``run.simulator`` over ``simulator``'s own settings (so a scenario
    that sets nothing leaves it as built)."""
    fields = dict(scenario.run.simulator)
    defaults = ExtractSimulatorConfig(simulator)
    return _load_typed(SimulatorConfig, fields, defaults, "run.simulator", scenario.source)


def apply_simulator_config(simulator: Simulator, scenario: Scenario) -> None:
    """Applies the scenario's ``run.simulator`` settings to ``simulator``
    with Drake's ``ApplySimulatorConfig``; nothing when it sets none.

    Raises:
        ScenarioError: naming ``run.simulator`` when Drake refuses a value
            (e.g. an unknown ``integration_scheme``).
    """
    if not scenario.run.simulator:
        return  # untouched: the episodes stay the ones recorded
    config = simulator_config(simulator, scenario)
    try:
        ApplySimulatorConfig(config, simulator)
    except (TypeError, ValueError, RuntimeError) as error:
        raise ScenarioError(f"{scenario.source}: run.simulator: {error}", "run.simulator") from None
