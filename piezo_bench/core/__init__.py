"""The numerical core of piezo_bench: the paper's models, no ROS.

Everything in SI units. See ``shared/spec/MODEL.md`` for the conventions.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# Submodules load on first use (PEP 562): a node that only needs the load model does not
# pay for scipy.signal or the compiled kernel at start-up.
_EXPORTS: dict[str, str] = {
    'CoupledModel': 'stepping',
    'DaqParams': 'params',
    'ENERGY_FLOWS': 'stepping',
    'EfficiencyReport': 'efficiency',
    'EnergyBalance': 'efficiency',
    'HarvestFrame': 'harvester',
    'HysteresisParams': 'params',
    'LAB_LOADS_OHM': 'params',
    'LoadParams': 'params',
    'MEASURED_SIGNALS': 'engine',
    'MeasuredFrame': 'measurement',
    'MeasurementChain': 'measurement',
    'PORT_SIGNALS': 'engine',
    'ParameterError': 'errors',
    'PowerFigures': 'efficiency',
    'ProfileExcitation': 'utm',
    'ProfileRoad': 'road',
    'QuarterCarParams': 'params',
    'QuarterCarPlant': 'quarter_car',
    'ROAD_CLASS_S0_M3': 'params',
    'ResistiveLoad': 'harvester',
    'RoadFrame': 'road',
    'RoadGenerator': 'road',
    'RoadParams': 'params',
    'SimulationResult': 'engine',
    'SineExcitation': 'utm',
    'StepExcitation': 'utm',
    'StepFrame': 'stepping',
    'StepSimulator': 'stepping',
    'TransducerParams': 'params',
    'build_force_driven_model': 'transducer',
    'build_road_model': 'quarter_car',
    'iso8608_psd': 'road',
    'quantise': 'measurement',
    'rigid_stack_transfer': 'quarter_car',
    'simpson_integral': 'integrate',
    'simulate_road': 'engine',
    'simulate_road_split': 'engine',
    'StackLaw': 'quarter_car',
    'StrutLaw': 'quarter_car',
    'build_strut_driven_model': 'quarter_car',
    'residual_force': 'quarter_car',
    'simulate_utm': 'engine',
    'spatial_psd': 'road',
    'warm_up_kernels': 'stepping',
    'compile_kernels': 'stepping',
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        msg = f'module {__name__!r} has no attribute {name!r}'
        raise AttributeError(msg)
    value = getattr(importlib.import_module(f'.{module}', __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:
    from .efficiency import EfficiencyReport, EnergyBalance, PowerFigures
    from .engine import (
        MEASURED_SIGNALS,
        PORT_SIGNALS,
        SimulationResult,
        simulate_road,
        simulate_road_split,
        simulate_utm,
    )
    from .errors import ParameterError
    from .harvester import HarvestFrame, ResistiveLoad
    from .integrate import simpson_integral
    from .measurement import MeasuredFrame, MeasurementChain, quantise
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
    from .quarter_car import (
        QuarterCarPlant,
        StackLaw,
        StrutLaw,
        build_road_model,
        build_strut_driven_model,
        residual_force,
        rigid_stack_transfer,
    )
    from .road import ProfileRoad, RoadFrame, RoadGenerator, iso8608_psd, spatial_psd
    from .stepping import ENERGY_FLOWS, CoupledModel, StepFrame, StepSimulator, compile_kernels, warm_up_kernels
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
    'StackLaw',
    'StepExcitation',
    'StepFrame',
    'StepSimulator',
    'StrutLaw',
    'TransducerParams',
    'build_force_driven_model',
    'build_road_model',
    'build_strut_driven_model',
    'compile_kernels',
    'iso8608_psd',
    'quantise',
    'residual_force',
    'rigid_stack_transfer',
    'simpson_integral',
    'simulate_road',
    'simulate_road_split',
    'simulate_utm',
    'spatial_psd',
    'warm_up_kernels',
]
