"""A bench run's configuration, shared by the in-process engine and the node bench."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import ParameterError
from ..core.params import CircuitParams, DaqParams, LoadParams, RoadParams, TransducerParams
from ..core.utm import Excitation, ProfileExcitation, SineExcitation, StepExcitation

if TYPE_CHECKING:  # the engines load their kernels: only when a run needs them
    from ..core.engine import SimulationResult
    from ..core.road import ProfileRoad
from ..csvio import read_columns
from ..frames import MAX_DURATION_S
from .stack_params import stack_overrides

__all__ = [
    'SIGNAL_BYTES_PER_SAMPLE',
    'RunConfig',
    'check_fits_in_memory',
    'memory_available_bytes',
    'report_dict',
    'run_inprocess',
]


def _require_given_positive(name: str, value: float) -> None:
    """A value as the user gave it must be a finite number > 0 (``inf``, ``nan`` named as such)."""
    if not math.isfinite(value):
        msg = f'{name} must be a finite number > 0, got {value!r}'
        raise ParameterError(msg)
    if value <= 0.0:
        msg = f'{name} must be > 0, got {value!r}'
        raise ParameterError(msg)


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run. Units as on the command line (km/h, kN, kOhm)."""

    scenario: str = 'road'
    duration_s: float | None = None
    seed: int = 1
    load_kohm: float = 51.43
    sample_rate_hz: float = 1000.0
    frame_size: int = 100
    # road
    road_class: str = 'C'
    speed_kmh: float = 50.0
    road_profile: str | None = None
    # utm
    waveform: str = 'sine'
    force_kn: float = 1.0
    frequency_hz: float = 2.0
    cycles: int = 10
    profile: str | None = None
    # the stack: Table 5 unless given (``--stack-params``, e.g. what identify fitted)
    stack: TransducerParams | None = None
    # the harvesting circuit (MODEL.md section 8); None: the paper's resistor, load_kohm
    circuit: str | None = None
    storage_uf: float = 100.0
    battery_v: float | None = None
    dc_load_kohm: float | None = None
    sensor_node: bool = False
    gamma: float = 0.75
    inversion_inductance_mh: float = 47.0
    diode_drop_v: float = 0.2
    conversion_efficiency: float = 0.8
    min_swing_n: float = 0.0
    # runtime
    real_time: bool = False
    substeps: int = 1

    def __post_init__(self) -> None:
        if self.scenario not in ('road', 'utm'):
            msg = f'scenario must be road or utm, got {self.scenario!r}'
            raise ParameterError(msg)
        if self.waveform not in ('step', 'sine', 'profile'):
            msg = f'waveform must be step, sine or profile, got {self.waveform!r}'
            raise ParameterError(msg)
        if not isinstance(self.frame_size, int) or not 1 <= self.frame_size <= 10000:
            msg = f'frame_size must be an integer in [1, 10000], got {self.frame_size!r}'
            raise ParameterError(msg)
        if not isinstance(self.cycles, int) or self.cycles < 1:
            msg = f'cycles must be a positive integer, got {self.cycles!r}'
            raise ParameterError(msg)
        if self.duration_s is not None:
            _require_given_positive('duration_s', self.duration_s)
        _require_given_positive('sample_rate_hz', self.sample_rate_hz)
        _require_given_positive('load_kohm', self.load_kohm)
        # in the units the user gave them (the core checks them again, in SI)
        _require_given_positive('speed_kmh', self.speed_kmh)
        if not (math.isfinite(self.force_kn) and 0.0 <= self.force_kn <= 25.0):
            msg = f'force_kn must lie in [0, 25] kN (the load cell range, compression only), got {self.force_kn!r}'
            raise ParameterError(msg)
        _require_given_positive('frequency_hz', self.frequency_hz)
        preload_kn = SineExcitation().min_force_n / 1e3
        if self.scenario == 'utm' and self.waveform == 'sine' and self.force_kn < preload_kn:
            msg = f"force_kn must be at least the sine's {preload_kn:g} kN pre-load, got {self.force_kn!r}"
            raise ParameterError(msg)
        if self.scenario == 'utm' and self.waveform == 'profile' and not self.profile:
            msg = 'waveform profile needs --profile FILE.csv'
            raise ParameterError(msg)
        for name in ('storage_uf', 'inversion_inductance_mh', 'dc_load_kohm', 'battery_v'):
            value = getattr(self, name)
            if value is not None:
                _require_given_positive(name, value)
        self.circuit_params()  # a bad circuit option is an error before anything runs
        # the length, given or what --cycles make of the period (a profile is as long as its file)
        length = self.duration_s
        if length is None and self.scenario == 'utm' and self.waveform != 'profile':
            length = self.resolved_duration_s()
        if length is not None and length > MAX_DURATION_S:
            most = f'at most {MAX_DURATION_S:g} s ({MAX_DURATION_S / 86400.0:.0f} days)'
            if self.duration_s is not None:
                msg = f'duration_s must be {most}, got {length:g} s'
            else:
                msg = f'cycles must make a run of {most}; {self.cycles} cycles last {length:g} s'
            raise ParameterError(msg)

    def circuit_params(self) -> CircuitParams:
        """The circuit of this run in SI units (by default the paper's resistor, ``load_kohm``)."""
        dc_loads = [
            flag
            for flag, given in (
                ('--battery-v', self.battery_v is not None),
                ('--dc-load-kohm', self.dc_load_kohm is not None),
                ('--sensor-node', self.sensor_node),
            )
            if given
        ]
        if self.circuit in (None, 'resistive'):
            if dc_loads:
                msg = (
                    f'{dc_loads[0]} is a DC load behind an interface circuit; the resistor has none '
                    '(give --circuit bridge, sshi_parallel, sshi_series or sece)'
                )
                raise ParameterError(msg)
            return CircuitParams(resistance_ohm=self.load_kohm * 1e3)
        if len(dc_loads) > 1:
            msg = f'give one DC load, not {" and ".join(dc_loads)}'
            raise ParameterError(msg)
        dc_load = 'battery' if self.battery_v is not None else 'sensor' if self.sensor_node else 'resistor'
        # divided, not multiplied by 1e-6 / 1e-3: 100 uF is then 100e-6 F to the bit, as the core's own
        # default (100 * 1e-6 is an ulp below), so a bench run and the in-process engines agree bit for bit
        return CircuitParams(
            circuit=self.circuit,
            storage_f=self.storage_uf / 1e6,
            dc_load=dc_load,
            battery_v=self.battery_v or 0.0,
            dc_load_ohm=(self.dc_load_kohm * 1e3) if self.dc_load_kohm is not None else CircuitParams.dc_load_ohm,
            gamma=self.gamma,
            inversion_inductance_h=self.inversion_inductance_mh / 1e3,
            diode_drop_v=self.diode_drop_v,
            conversion_efficiency=self.conversion_efficiency,
            min_swing_n=self.min_swing_n,
        )

    @property
    def load(self) -> LoadParams:
        return LoadParams(resistance_ohm=self.load_kohm * 1e3)

    @property
    def road_params(self) -> RoadParams:
        return RoadParams(
            road_class=self.road_class,
            speed_m_per_s=self.speed_kmh / 3.6,
            seed=self.seed,
            sample_rate_hz=self.sample_rate_hz,
        )

    def road_source(self) -> RoadParams | ProfileRoad:
        if self.road_profile is None:
            return self.road_params
        from ..core.road import ProfileRoad

        cols = read_columns(self.road_profile, ('time_s', 'road_height_m'))
        return ProfileRoad(cols['time_s'], cols['road_height_m'], self.sample_rate_hz)

    def excitation(self) -> Excitation:
        if self.waveform == 'step':
            return StepExcitation(force_n=self.force_kn * 1e3)
        if self.waveform == 'sine':
            return SineExcitation(max_force_n=self.force_kn * 1e3, frequency_hz=self.frequency_hz)
        assert self.profile is not None
        cols = read_columns(self.profile, ('time_s', 'force_N'))
        return ProfileExcitation(tuple(cols['time_s']), tuple(cols['force_N']))

    def resolved_duration_s(self) -> float:
        """The run's length: given, or from the excitation / profile."""
        if self.duration_s is not None:
            return float(self.duration_s)
        if self.scenario == 'road':
            if self.road_profile is not None:
                cols = read_columns(self.road_profile, ('time_s', 'road_height_m'))
                span = float(cols['time_s'][-1] - cols['time_s'][0])
                return math.floor(span * self.sample_rate_hz + 1e-9) / self.sample_rate_hz  # on the sample grid
            return 60.0
        excitation = self.excitation()
        if isinstance(excitation, ProfileExcitation):
            return excitation.duration_s
        return self.cycles * excitation.period_s

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out['duration_s'] = self.resolved_duration_s()
        return out

    def period_s(self) -> float | None:
        """The excitation period of a periodic run (``None`` for roads and aperiodic profiles)."""
        if self.scenario == 'road':
            return None
        excitation = self.excitation()
        return excitation.period_s

    def total_frames(self) -> int:
        samples = round(self.resolved_duration_s() * self.sample_rate_hz) + 1
        return -(-samples // self.frame_size)

    def node_overrides(self) -> dict[str, dict[str, Any]]:
        """``-p`` overrides per node that turn the scenario YAML into this run."""
        source: dict[str, Any] = {
            'duration_s': self.resolved_duration_s(),
            'frame_size': self.frame_size,
            'sample_rate_hz': self.sample_rate_hz,
            'real_time': self.real_time,
        }
        period = self.period_s()
        stack = stack_overrides(self.stack) if self.stack is not None else {}
        circuit = self.circuit_params()
        harvester: dict[str, Any] = {'load.resistance_ohm': self.load_kohm * 1e3}
        drive = 'strut' if self.scenario == 'road' else 'force'
        if not circuit.is_resistive:
            harvester.update({k: v for k, v in asdict(circuit).items() if k != 'resistance_ohm'})
        overrides: dict[str, dict[str, Any]] = {
            'harvester': harvester,
            # on a road the car's strut drives the stack (`TransducerNode`), at the UTM its force
            'transducer': {'substeps': self.substeps, 'driven_by': drive, **stack},
            'efficiency_monitor': {'period_s': 0.0 if period is None else float(period)},
        }
        if self.scenario == 'road':
            # validate here: a bad class is a one-line error before any node starts
            self.road_params  # noqa: B018
            source.update(
                {
                    'road.road_class': self.road_class,
                    'road.speed_m_per_s': self.speed_kmh / 3.6,
                    'road.seed': self.seed,
                    'profile_file': str(Path(self.road_profile).resolve()) if self.road_profile else '',
                }
            )
            overrides['road_generator'] = source
        else:
            self.excitation()
            source.update(
                {
                    'waveform': self.waveform,
                    'force_n': self.force_kn * 1e3,
                    'frequency_hz': self.frequency_hz,
                    'profile_file': str(Path(self.profile).resolve()) if self.profile else '',
                }
            )
            overrides['utm'] = source
        return overrides


# What the in-process engine holds per sample (every signal of the run, for its report and
# its bag): peak RSS grew by 259 B per sample from a 60 s to a 300 s road with the resistor,
# 375 B with the bridge (2026-12-16); 400 B covers both, with some room.
SIGNAL_BYTES_PER_SAMPLE = 400


def memory_available_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` (what can be allocated without swapping); None elsewhere."""
    try:
        for line in Path('/proc/meminfo').read_text().splitlines():
            if line.startswith('MemAvailable:'):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_fits_in_memory(config: RunConfig) -> None:
    """A one-line `ParameterError` if the run's signals cannot fit in this machine's free memory."""
    span = config.resolved_duration_s() * config.sample_rate_hz
    samples = round(span) + 1 if math.isfinite(span) else math.inf
    needed = samples * SIGNAL_BYTES_PER_SAMPLE
    available = memory_available_bytes()
    if available is not None and needed > available:
        msg = (
            f'a {config.resolved_duration_s():g} s run at {config.sample_rate_hz:g} Hz holds {samples:.3g} samples, '
            f'about {needed / 2**30:.3g} GiB in memory; {available / 2**30:.3g} GiB are free '
            f'(a shorter --duration-s, or several runs)'
        )
        raise ParameterError(msg)


def run_inprocess(config: RunConfig, keep_signals: bool = True) -> tuple[SimulationResult, dict[str, Any]]:
    """Run the tightly coupled in-process engine; return the result and its report dict.

    ``keep_signals=False``: a road's result holds no signals, and it runs in pieces, in the
    same memory however long it is; a UTM run (periodic) keeps its signals for its cycles.
    """
    if keep_signals or config.scenario != 'road':
        check_fits_in_memory(config)  # before anything is allocated
    from ..core.engine import simulate_road, simulate_utm

    duration = config.resolved_duration_s()
    daq = DaqParams(sample_rate_hz=config.sample_rate_hz)
    if config.scenario == 'road':
        result = simulate_road(
            config.road_source(),
            duration,
            transducer=config.stack,
            load=config.load,
            daq=daq,
            substeps=config.substeps,
            circuit=config.circuit_params(),
            keep_signals=keep_signals,
        )
    else:
        result = simulate_utm(
            config.excitation(),
            duration,
            transducer=config.stack,
            load=config.load,
            daq=daq,
            sample_rate_hz=config.sample_rate_hz,
            substeps=config.substeps,
            circuit=config.circuit_params(),
        )
    wall = result.wall_time_s  # the engine's own time; the command's is the CLI's to add
    report = result.report.to_dict()
    if result.circuit is not None:
        report['circuit'] = result.circuit
    return result, report_dict(config, 'inprocess', report, wall)


def report_dict(config: RunConfig, engine: str, report: dict[str, Any], wall_time_s: float) -> dict[str, Any]:
    """The JSON report of a run (keys fixed by the bench's contract)."""
    duration = float(report['duration_s'])
    return {
        'scenario': config.scenario,
        'engine': engine,
        'seed': config.seed,
        'duration_s': duration,
        'samples': int(report['samples']),
        'wall_time_s': wall_time_s,
        'real_time_factor': duration / wall_time_s if wall_time_s > 0 else float('inf'),
        # what they measure: the engine's run (in-process: the simulation; nodes: go to report)
        'engine_wall_time_s': wall_time_s,
        'engine_real_time_factor': duration / wall_time_s if wall_time_s > 0 else float('inf'),
        'ideal': report['ideal'],
        'measured': report['measured'],
        'energy_balance': report['energy_balance'],
        **({'circuit': report['circuit']} if report.get('circuit') is not None else {}),
        'config': config.to_dict(),
    }
