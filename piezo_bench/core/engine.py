"""In-process engines: the models coupled tightly in one loop, for reference and speed.

`simulate_utm` loads the stack with the UTM's force; `simulate_road` drives the quarter car
with the stack in its strut over an ISO 8608 (or given) road. Both return a
`SimulationResult` with the sampled signals, the measured signals of the DAQ emulation
and the `EfficiencyReport`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .circuits import CircuitFrame, CircuitSimulator, build_circuit_model
from .efficiency import (
    EfficiencyReport,
    IdealSignals,
    MeasuredSignals,
    RunningReport,
    circuit_report,
    efficiency_report,
    storage_energy_j,
)
from .errors import ParameterError, require_positive
from .measurement import MeasurementChain
from .params import CircuitParams, DaqParams, LoadParams, QuarterCarParams, RoadParams, TransducerParams
from .quarter_car import (
    QuarterCarPlant,
    StackLaw,
    StrutLaw,
    build_road_model,
    build_strut_driven_model,
    residual_force,
)
from .road import ProfileRoad, RoadGenerator
from .stepping import CoupledModel, StepFrame, StepSimulator, concatenate_frames
from .transducer import build_force_driven_model
from .utm import Excitation, ProfileExcitation

__all__ = [
    'MEASURED_SIGNALS',
    'PORT_SIGNALS',
    'STREAM_CHUNK_SAMPLES',
    'SimulationResult',
    'simulate_road',
    'simulate_road_split',
    'simulate_utm',
]

FloatArray = NDArray[np.float64]

#: Ideal port signals every result carries, SI units.
PORT_SIGNALS: tuple[str, ...] = ('force', 'displacement', 'velocity', 'voltage', 'current')
#: Measured signals (DAQ emulation), SI units.
MEASURED_SIGNALS: tuple[str, ...] = tuple(f'measured_{name}' for name in PORT_SIGNALS)


@dataclass
class SimulationResult:
    """Signals by name (SI), the efficiency report and how long the simulation took."""

    scenario: str
    sample_period_s: float
    signals: dict[str, FloatArray]
    report: EfficiencyReport
    wall_time_s: float
    parameters: dict[str, object] = field(default_factory=dict)
    circuit: dict[str, object] | None = None  # the report's circuit object (`circuit_report`)

    @property
    def time_s(self) -> FloatArray:
        return self.signals['time']

    @property
    def duration_s(self) -> float:
        return self.report.duration_s

    @property
    def real_time_factor(self) -> float:
        return self.duration_s / self.wall_time_s if self.wall_time_s > 0.0 else math.inf


def _sample_times(n: int, sample_period_s: float) -> FloatArray:
    return np.asarray(np.arange(n, dtype=np.float64) * sample_period_s, dtype=np.float64)


#: Samples per piece of a road that keeps no signals (`simulate_road`'s ``keep_signals=False``):
#: a piece's signals take ~260 B a sample, so ~34 MB, however long the road.
STREAM_CHUNK_SAMPLES = 2**17


#: The smallest piece: one frame of the node bench (with a circuit, pieces of a few samples
#: move P_ele by ~1e-8, pieces of a frame and more by rounding only).
MIN_CHUNK_SAMPLES = 100


def _chunk(chunk_samples: int) -> int:
    if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, int) or chunk_samples < MIN_CHUNK_SAMPLES:
        msg = f'chunk_samples must be an integer >= {MIN_CHUNK_SAMPLES}, got {chunk_samples!r}'
        raise ParameterError(msg)
    return chunk_samples


def _sample_count(duration_s: float, sample_period_s: float) -> int:
    require_positive('duration_s', duration_s)
    n = round(duration_s / sample_period_s) + 1
    if n < 3:
        msg = f'duration_s must span at least 2 samples, got {duration_s!r}'
        raise ParameterError(msg)
    return n


def _finish(
    scenario: str,
    sim: StepSimulator | CircuitSimulator,
    frame: StepFrame,
    daq: DaqParams | None,
    period_s: float | None,
    extra: dict[str, FloatArray],
    started: float,
    parameters: dict[str, object],
) -> SimulationResult:
    h = sim.sample_period_s
    signals: dict[str, FloatArray] = {'time': _sample_times(len(frame), h)}
    signals.update(extra)
    for name in PORT_SIGNALS:
        signals[name] = frame.output(name)
    signals['stored_energy'] = frame.stored_energy
    for index, flow in enumerate(('step_mechanical_J', 'step_electrical_J', 'step_damping_J')):
        signals[flow] = frame.energy[:, index]  # exact energy of the interval ending at each sample
    signals['step_hysteresis_J'] = frame.dissipated
    signals['hysteresis_voltage'] = frame.hysteresis_voltage
    signals['terminal_charge'] = frame.terminal_charge
    ideal = _ideal_signals(frame, h, signals)
    measured = None
    if daq is not None:
        chain = MeasurementChain(daq)
        m = chain.process(signals['force'], signals['displacement'], signals['voltage'], signals['current'])
        for name in PORT_SIGNALS:
            signals[f'measured_{name}'] = getattr(m, name)
        measured = MeasuredSignals(h, m.force, m.velocity, m.voltage, m.current)
        parameters['adc_clipped_samples'] = dict(chain.clipped_total)
    report = efficiency_report(ideal, measured, period_s, frame.stored_energy)
    circuit = parameters.get('circuit')
    summary = None
    if isinstance(frame, CircuitFrame):
        assert isinstance(circuit, CircuitParams)
        signals.update(_circuit_signals(frame))
        summary = _circuit_summary(circuit, frame, report.duration_s)
    elif isinstance(circuit, CircuitParams):
        summary = _resistor_summary(circuit, report.duration_s, float(np.sum(frame.energy[:, 1])))
    return SimulationResult(
        scenario=scenario,
        sample_period_s=h,
        signals=signals,
        report=report,
        wall_time_s=time.perf_counter() - started,
        parameters=parameters,
        circuit=summary,
    )


def _resistor_summary(circuit: CircuitParams, duration_s: float, electrical_j: float) -> dict[str, object]:
    """The circuit object of the resistor: all it takes is its DC load's."""
    return circuit_report(circuit, duration_s, electrical_j, electrical_j, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _streamed(
    scenario: str,
    sim: StepSimulator | CircuitSimulator,
    n: int,
    next_input: Callable[[int], FloatArray],
    daq: DaqParams | None,
    parameters: dict[str, object],
    started: float,
    chunk_samples: int,
) -> SimulationResult:
    """A run in pieces of ``chunk_samples`` that keeps no signals, only what its report needs:
    memory stays that of one piece however long the run. ``next_input(count)`` gives the
    known input of the next ``count`` samples. Aperiodic runs only (`RunningReport`)."""
    h = sim.sample_period_s
    running = RunningReport(h)
    chain = MeasurementChain(daq) if daq is not None else None
    totals = np.zeros(0)
    first_state: FloatArray | None = None  # storage voltage and inductor current at the first sample
    last_state = np.zeros(2)  # and at the latest
    wakes = 0.0
    for first in range(0, n, chunk_samples):
        frame = sim.advance(next_input(min(chunk_samples, n - first)))
        port = {name: frame.output(name) for name in PORT_SIGNALS}
        measured = None
        if chain is not None:
            m = chain.process(port['force'], port['displacement'], port['voltage'], port['current'])
            measured = MeasuredSignals(h, m.force, m.velocity, m.voltage, m.current)
        running.add(_ideal_signals(frame, h, port), measured, frame.stored_energy)
        sums = np.sum(frame.energy, axis=0)
        totals = sums if first == 0 else totals + sums
        if isinstance(frame, CircuitFrame):
            wakes += float(np.sum(frame.wakes))
            if first_state is None:
                first_state = np.array([frame.storage_voltage[0], frame.inductor_current[0]])
            last_state = np.array([frame.storage_voltage[-1], frame.inductor_current[-1]])
        del frame, port, measured  # the next piece is allocated without this one
    report = running.report()
    if chain is not None:
        parameters['adc_clipped_samples'] = dict(chain.clipped_total)
    circuit = parameters.get('circuit')
    summary = None
    if first_state is not None:
        assert isinstance(circuit, CircuitParams)
        v_ends, i_ends = np.stack([first_state, last_state], axis=1)
        summary = _circuit_summary_of(circuit, totals, v_ends, i_ends, wakes, report.duration_s)
    elif isinstance(circuit, CircuitParams):
        summary = _resistor_summary(circuit, report.duration_s, float(totals[1]))
    return SimulationResult(
        scenario=scenario,
        sample_period_s=h,
        signals={},
        report=report,
        wall_time_s=time.perf_counter() - started,
        parameters=parameters,
        circuit=summary,
    )


def _ideal_signals(frame: StepFrame, h: float, signals: dict[str, FloatArray]) -> IdealSignals:
    """The report's ideal inputs; ``signals`` holds the frame's port signals by name."""
    return IdealSignals(
        sample_period_s=h,
        mechanical_power=signals['force'] * signals['velocity'],
        electrical_power=signals['voltage'] * signals['current'],
        step_mechanical_J=frame.energy[:, 0],
        step_electrical_J=frame.energy[:, 1],
        step_damping_J=frame.energy[:, 2],
        step_hysteresis_J=frame.dissipated,
    )


def _circuit_signals(frame: CircuitFrame) -> dict[str, FloatArray]:
    assert frame.circuit is not None
    return {
        'storage_voltage': frame.storage_voltage,
        'storage_energy': storage_energy_j(frame.circuit.params, frame.storage_voltage),
        'inductor_current': frame.inductor_current,
        'circuit_mode': frame.modes.astype(np.float64),
        'step_dc_load_J': frame.energy[:, 3],
        'step_diodes_J': frame.energy[:, 4],
        'step_switch_J': frame.energy[:, 5],
        'sensor_wakes': frame.wakes,
    }


def _circuit_summary(params: CircuitParams, frame: CircuitFrame, duration_s: float) -> dict[str, object]:
    return _circuit_summary_of(
        params,
        np.sum(frame.energy, axis=0),
        frame.storage_voltage[[0, -1]],
        frame.inductor_current[[0, -1]],
        float(np.sum(frame.wakes)),
        duration_s,
    )


def _circuit_summary_of(
    params: CircuitParams,
    totals: FloatArray,
    storage_voltage_ends: FloatArray,
    inductor_current_ends: FloatArray,
    sensor_wakes: float,
    duration_s: float,
) -> dict[str, object]:
    """The circuit object from the run's energy totals (`CIRCUIT_FLOWS`) and its end states."""
    storage = storage_energy_j(params, storage_voltage_ends)
    i_l = inductor_current_ends
    return circuit_report(
        params,
        duration_s,
        electrical_j=float(totals[1]),
        dc_load_j=float(totals[3]),
        diodes_j=float(totals[4]),
        switch_j=float(totals[5]),
        storage_change_j=float(storage[1] - storage[0]),
        inductor_change_j=float(0.5 * params.inversion_inductance_h * (i_l[1] ** 2 - i_l[0] ** 2)),
        storage_voltage_v=float(storage_voltage_ends[-1]),
        sensor_wakes=sensor_wakes,
    )


def _stack_simulator(
    plant: Callable[[float], CoupledModel], circuit: CircuitParams | None, load: LoadParams, h: float, substeps: int
) -> StepSimulator | CircuitSimulator:
    """The plant closed by its circuit: a resistor is a conductance of the plant itself."""
    if circuit is None or circuit.is_resistive:
        return StepSimulator(plant(load.conductance_s), h, substeps)
    return CircuitSimulator(build_circuit_model(plant(0.0), circuit), h, substeps)


def _concatenate(frames: list[StepFrame]) -> StepFrame:
    circuit_frames = [f for f in frames if isinstance(f, CircuitFrame)]
    return CircuitFrame.concatenate(circuit_frames) if circuit_frames else concatenate_frames(frames)


def _load_of(load: LoadParams | None, circuit: CircuitParams | None) -> LoadParams:
    if circuit is not None and circuit.is_resistive:
        if load is not None and load.resistance_ohm != circuit.resistance_ohm:
            msg = f'load {load.resistance_ohm} Ohm and circuit resistive {circuit.resistance_ohm} Ohm: give one'
            raise ParameterError(msg)
        return LoadParams(circuit.resistance_ohm)
    return load or LoadParams()


def simulate_utm(
    excitation: Excitation,
    duration_s: float,
    transducer: TransducerParams | None = None,
    load: LoadParams | None = None,
    daq: DaqParams | None = None,
    sample_rate_hz: float = 1000.0,
    substeps: int = 1,
    circuit: CircuitParams | None = None,
) -> SimulationResult:
    """The stack in the UTM: prescribed force, leads on the resistive load or a ``circuit``.

    Parameters
    ----------
    excitation : StepExcitation, SineExcitation or ProfileExcitation
        The force programme [N].
    duration_s : float
        Length of the run [s].
    transducer, load, daq : optional
        Table 5 stack, 51.43 kOhm load, dSpace chain by default.
    sample_rate_hz : float
        Bench sample rate [Hz].
    substeps : int
        Exact sub-steps per sample (for convergence studies).
    circuit : CircuitParams, optional
        An interface circuit of MODEL.md section 8 in place of ``load``.
    """
    started = time.perf_counter()
    transducer = transducer or TransducerParams()
    load = _load_of(load, circuit)
    require_positive('sample_rate_hz', sample_rate_hz)
    h = 1.0 / sample_rate_hz
    n = _sample_count(duration_s, h)
    force = excitation.force(_sample_times(n, h))
    sim = _stack_simulator(lambda g: build_force_driven_model(transducer, g), circuit, load, h, substeps)
    period = getattr(excitation, 'period_s', None)
    if isinstance(excitation, ProfileExcitation):
        period = excitation.period_s
    frame = sim.advance(force[:, None])
    return _finish(
        'utm',
        sim,
        frame,
        daq if daq is not None else DaqParams(sample_rate_hz=sample_rate_hz),
        period,
        {},
        started,
        {'excitation': excitation, 'load': load, 'transducer': transducer, 'circuit': circuit},
    )


def _road_source(road: RoadParams | ProfileRoad) -> tuple[RoadGenerator | ProfileRoad, float]:
    """A fresh source of road samples and its sample rate [Hz]."""
    if isinstance(road, RoadParams):
        return RoadGenerator(road), road.sample_rate_hz
    return road.rewound(), 1.0 / road.sample_period_s


def simulate_road(
    road: RoadParams | ProfileRoad | None = None,
    duration_s: float = 60.0,
    car: QuarterCarParams | None = None,
    transducer: TransducerParams | None = None,
    load: LoadParams | None = None,
    daq: DaqParams | None = None,
    substeps: int = 1,
    circuit: CircuitParams | None = None,
    keep_signals: bool = True,
    chunk_samples: int = STREAM_CHUNK_SAMPLES,
) -> SimulationResult:
    """Quarter car with the stack in the strut over a road, all coupled in one exact step.

    Parameters
    ----------
    road : RoadParams or ProfileRoad
        ISO 8608 road (class C at 50 km/h, seed 1, 1 kHz by default) or a given profile.
    duration_s : float
        Length of the run [s].
    car, transducer, load, daq : optional
        Table 7 car, Table 5 stack, 51.43 kOhm load, dSpace chain by default.
    substeps : int
        Exact sub-steps per sample (for convergence studies).
    circuit : CircuitParams, optional
        An interface circuit of MODEL.md section 8 in place of ``load``.
    keep_signals : bool
        False: the result holds no signals (``signals`` is empty), only the report and the
        circuit object, and a road longer than ``chunk_samples`` runs in pieces of that
        many samples, so memory stays flat however long the road (a 3-hour drive in the
        memory of a 2-minute one). Its figures equal the whole run's to rounding.
    chunk_samples : int
        Samples per piece without signals (at least `MIN_CHUNK_SAMPLES`).
    """
    started = time.perf_counter()
    road = road if road is not None else RoadParams()
    car = car or QuarterCarParams()
    transducer = transducer or TransducerParams()
    load = _load_of(load, circuit)
    source, sample_rate = _road_source(road)
    h = 1.0 / sample_rate
    n = _sample_count(duration_s, h)
    parameters: dict[str, object] = {
        'road': road,
        'car': car,
        'load': load,
        'transducer': transducer,
        'circuit': circuit,
    }
    daq = daq if daq is not None else DaqParams(sample_rate_hz=sample_rate)
    sim = _stack_simulator(lambda g: build_road_model(car, transducer, g), circuit, load, h, substeps)
    if not keep_signals and n > _chunk(chunk_samples):

        def heights(count: int) -> FloatArray:
            return source.generate(count).height[:, None]

        return _streamed('road', sim, n, heights, daq, parameters, started, chunk_samples)
    road_frame = source.generate(n)
    frame = sim.advance(road_frame.height[:, None])
    extra = {
        'road_height': road_frame.height,
        'road_rate': road_frame.rate,
        'unsprung_displacement': frame.state('unsprung_displacement'),
        'sprung_displacement': frame.state('sprung_displacement'),
    }
    result = _finish('road', sim, frame, daq, None, extra, started, parameters)
    if not keep_signals:
        result.signals = {}
    return result


def simulate_road_split(
    road: RoadParams | ProfileRoad | None = None,
    duration_s: float = 60.0,
    car: QuarterCarParams | None = None,
    transducer: TransducerParams | None = None,
    load: LoadParams | None = None,
    daq: DaqParams | None = None,
    frame_size: int = 100,
    residual_lag_frames: int = 2,
    circuit: CircuitParams | None = None,
) -> SimulationResult:
    """The node bench's coupling, in one process: quarter car and stack split into frames.

    Frame ``k`` of the strut's blocked force ``F_b`` (`StrutLaw`) comes from the quarter car
    carrying the stack as its announced `StackLaw`, with the stack's residual force of frame
    ``k - residual_lag_frames`` (each sample delayed by that many frames); the stack, in
    series with the strut's spring and damper, then integrates frame ``k`` exactly, the
    strut force ``F = F_b - k2 x - b2 x'`` closed inside its step. This is what the
    ``quarter_car`` and ``transducer`` nodes compute, sample for sample.
    """
    if not isinstance(residual_lag_frames, int) or residual_lag_frames < 1:
        msg = f'residual_lag_frames must be an integer >= 1, got {residual_lag_frames!r}'
        raise ParameterError(msg)
    started = time.perf_counter()
    road = road if road is not None else RoadParams()
    car = car or QuarterCarParams()
    transducer = transducer or TransducerParams()
    load = _load_of(load, circuit)
    source, sample_rate = _road_source(road)
    h = 1.0 / sample_rate
    n = _sample_count(duration_s, h)
    plant = QuarterCarPlant(car, h, StackLaw.of(transducer))
    strut = StrutLaw.of(car)
    sim = _stack_simulator(lambda g: build_strut_driven_model(transducer, g, strut), circuit, load, h, 1)
    heights, x1, x2, frames = [], [], [], []
    residuals = [np.zeros(frame_size)] * residual_lag_frames  # those of frames k - lag .. k - 1
    for first in range(0, n, frame_size):
        count = min(frame_size, n - first)
        road_frame = source.generate(count)
        plant_frame = plant.advance(road_frame.height, residuals.pop(0)[:count])
        stack_frame = sim.advance(plant_frame.blocked_force[:, None])
        residuals.append(
            residual_force(transducer, stack_frame.output('displacement'), stack_frame.state('internal_voltage'))
        )
        heights.append(road_frame.height)
        x1.append(plant_frame.unsprung_displacement)
        x2.append(plant_frame.sprung_displacement)
        frames.append(stack_frame)
    extra = {
        'road_height': np.concatenate(heights),
        'unsprung_displacement': np.concatenate(x1),
        'sprung_displacement': np.concatenate(x2),
    }
    return _finish(
        'road',
        sim,
        _concatenate(frames),
        daq if daq is not None else DaqParams(sample_rate_hz=sample_rate),
        None,
        extra,
        started,
        {
            'road': road,
            'car': car,
            'load': load,
            'transducer': transducer,
            'circuit': circuit,
            'coupling': 'frame-lagged residual',
        },
    )
