"""The numerical core of piezo_bench: the paper's models, no ROS.

Everything in SI units. See ``shared/spec/MODEL.md`` for the conventions.
"""

from __future__ import annotations

from .efficiency import EfficiencyReport, EnergyBalance, PowerFigures
from .engine import MEASURED_SIGNALS, PORT_SIGNALS, SimulationResult, simulate_road, simulate_utm
from .errors import ParameterError
from .harvester import HarvestFrame, ResistiveLoad
from .measurement import MeasuredFrame, MeasurementChain, quantise, simpson_integral
from .params import (
    LAB_LOADS_OHM,
    ROAD_CLASS_S0_M3,
    DaqParams,
    HysteresisParams,
    LoadParams,
    QuarterCarParams,
    RoadParams,
    TransducerParams,
)
from .quarter_car import QuarterCarPlant, build_road_model, rigid_stack_transfer
from .road import ProfileRoad, RoadFrame, RoadGenerator, iso8608_psd, spatial_psd
from .stepping import ENERGY_FLOWS, CoupledModel, StepFrame, StepSimulator
from .transducer import build_force_driven_model
from .utm import ProfileExcitation, SineExcitation, StepExcitation

__all__ = [
    'ENERGY_FLOWS',
    'LAB_LOADS_OHM',
    'MEASURED_SIGNALS',
    'PORT_SIGNALS',
    'ROAD_CLASS_S0_M3',
    'CoupledModel',
    'DaqParams',
    'EfficiencyReport',
    'EnergyBalance',
    'HarvestFrame',
    'HysteresisParams',
    'LoadParams',
    'MeasuredFrame',
    'MeasurementChain',
    'ParameterError',
    'PowerFigures',
    'ProfileExcitation',
    'ProfileRoad',
    'QuarterCarParams',
    'QuarterCarPlant',
    'ResistiveLoad',
    'RoadFrame',
    'RoadGenerator',
    'RoadParams',
    'SimulationResult',
    'SineExcitation',
    'StepExcitation',
    'StepFrame',
    'StepSimulator',
    'TransducerParams',
    'build_force_driven_model',
    'build_road_model',
    'iso8608_psd',
    'quantise',
    'rigid_stack_transfer',
    'simpson_integral',
    'simulate_road',
    'simulate_utm',
    'spatial_psd',
]
