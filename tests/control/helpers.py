"""Shared set-up for the balance tests: the in-process simulated rig, configs, designs."""

from __future__ import annotations

import dataclasses
import functools
import math

from rig.configuration import SimConfig, SimPlantConfig
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.design import design_lqr
from rig.control.loop import run_balance
from rig.control.ticklog import TICK_TOPIC, McapTickLog
from rig.logio import read_channel
from rig.plant import PlantParameters

NEAR_UPRIGHT = math.pi - 0.05


def sim_config(**changes) -> SimConfig:
    """The default simulated rig (Coulomb friction, the paper's values) started near upright."""
    plant_changes = {k[len("plant_"):]: changes.pop(k) for k in list(changes) if k.startswith("plant_")}
    plant = dataclasses.replace(SimPlantConfig(), **plant_changes)
    changes.setdefault("start_angle_rad", NEAR_UPRIGHT)
    return dataclasses.replace(SimConfig(), plant=plant, **changes)


def balance_config(**changes) -> BalanceConfig:
    return dataclasses.replace(BalanceConfig(), **changes)


@functools.lru_cache(maxsize=None)
def design_for(params: PlantParameters, rate_hz: float = 1000.0):
    cfg = BalanceConfig()
    return design_lqr(params, rate_hz, cfg.design.q, cfg.design.r)


def nominal_design(rate_hz: float = 1000.0):
    return design_for(BalanceConfig().nominal_plant.parameters(), rate_hz)


def balance_on_sim(sim: SimConfig, *, design=None, config: BalanceConfig | None = None, duration_s=3.0, faults=(), log_path=None):
    """Run the loop on a fresh in-process simulated rig; returns (result, rig) with the rig closed."""
    config = config or BalanceConfig()
    design = design or nominal_design(config.rate_hz)
    rig = open_rig(sim=True, sim_config=sim)
    log = McapTickLog(log_path) if log_path is not None else None
    try:
        result = run_balance(rig, design, config, duration_s=duration_s, faults=faults, log=log)
    finally:
        if log is not None:
            log.close()
    return result, rig


def read_ticks(path):
    """The /balance/tick channel as a structured array (field names of TICK_FIELDS)."""
    return read_channel(path, TICK_TOPIC).values
