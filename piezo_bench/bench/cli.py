"""`piezo-bench`: run the bench and work with its recordings."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from ..bag import BagError
from ..contract import REPLAYABLE
from ..core import ParameterError
from ..core.params import CIRCUITS, CircuitParams
from ..csvio import InputFileError, refuse_existing, write_columns
from ..jsonio import json_safe
from ..share import PackageDataError
from .runner import SOURCES as SOURCE_OF
from .runner import BenchError, BenchRunner, RunOutcome
from .scenario import RunConfig, report_dict, run_inprocess
from .stack_params import read_stack_params, stack_from_dict
from .sweep import SweepError
from .tables import format_report

__all__ = ['build_parser', 'main', 'node_run_report']

#: nodes: one process per node (the default, what `ros2 run` does); inprocess: the models
#: called in this process, no ROS; composed: the same nodes as components of one process.
ENGINES = ('nodes', 'inprocess', 'composed')


def _add_common_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--duration-s', type=float, default=None, help='simulated time [s]')
    parser.add_argument('--seed', type=int, default=1, help='random seed (road noise, DAQ noise)')
    parser.add_argument('--load-kohm', type=float, default=None, help='load resistance [kOhm] (51.43)')
    parser.add_argument('--frame-size', type=int, default=100, help='samples per frame')
    parser.add_argument('--report-json', type=Path, default=None, help='write the report as JSON here')
    parser.add_argument('--engine', choices=ENGINES, default=ENGINES[0], help='how to run the models')
    parser.add_argument('--substeps', type=int, default=1, help='exact sub-steps per sample')
    parser.add_argument(
        '--stack-params',
        type=Path,
        default=None,
        help="the stack's parameters (a transducer YAML, e.g. identify --out)",
    )
    parser.add_argument('--bag', type=Path, default=None, help='record every topic into this bag directory')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='bag storage format')
    parser.add_argument('--real-time', action='store_true', help='pace the source to the wall clock')
    parser.add_argument('--domain-id', type=int, default=None, help='ROS domain of the node bench (default: random)')
    parser.add_argument('--timeout-s', type=float, default=10.0, help='a node silent this long fails the run [s]')
    parser.add_argument('--log-dir', type=Path, default=None, help='node logs (default: a temporary folder)')
    parser.add_argument('--profile-dir', type=Path, default=None, help='every node writes a cProfile of its run here')
    parser.add_argument('--external', type=_names, default=(), help='NAME[,NAME...]: your own nodes stand in')
    _add_circuit_options(parser)
    _add_live_options(parser)


def _add_circuit_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group('harvesting circuit (MODEL.md section 8; default: the resistor --load-kohm)')
    group.add_argument('--circuit', choices=CIRCUITS, default=None, help='the interface circuit on the leads')
    # default None: an option given for a circuit that has no such part is an error (see
    # `_refuse_unused_circuit_options`); RunConfig holds the defaults
    group.add_argument('--storage-uf', type=float, default=None, help='storage capacitor C_s [uF] (100)')
    loads = group.add_mutually_exclusive_group()
    loads.add_argument('--battery-v', type=float, default=None, help='DC load: a battery held at V [V]')
    loads.add_argument('--dc-load-kohm', type=float, default=None, help='DC load: a resistor on C_s [kOhm] (100)')
    loads.add_argument('--sensor-node', action='store_true', help='DC load: the wheel sensor node (3 V, 100 uJ)')
    group.add_argument('--gamma', type=float, default=None, help='SSHI inversion factor, in [0, 1) (0.75)')
    group.add_argument('--inversion-inductance-mh', type=float, default=None, help='SSHI / SECE inductor [mH] (47)')
    group.add_argument('--diode-drop-v', type=float, default=None, help='forward drop of each diode [V] (0.2)')
    group.add_argument('--conversion-efficiency', type=float, default=None, help="SECE converter's efficiency (0.8)")
    group.add_argument(
        '--min-swing-n', type=float, default=None, help="SSHI / SECE switching peak detector's hysteresis [N] (0)"
    )


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with its errors as one line, as every other error of the command."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f'piezo-bench: error: {message} (see {self.prog} --help)\n')


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog='piezo-bench',
        description='Virtual test bench for piezoelectric energy harvesting in suspensions.',
    )
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run an experiment and print its efficiency report')
    kinds = run.add_subparsers(dest='scenario', required=True)
    road = kinds.add_parser('road', help='quarter car on an ISO 8608 road')
    road.add_argument('--road-class', default='C', help='ISO 8608 class A-H')
    road.add_argument('--speed-kmh', type=float, default=50.0, help='vehicle speed [km/h]')
    road.add_argument('--road-profile', default=None, help='CSV with time_s, road_height_m instead of noise')
    _add_common_run_options(road)
    utm = kinds.add_parser('utm', help='the stack in the universal test machine')
    utm.add_argument('--waveform', choices=('step', 'sine', 'profile'), default='sine')
    utm.add_argument('--force-kn', type=float, default=1.0, help='step force or sine peak force [kN]')
    utm.add_argument('--frequency-hz', type=float, default=2.0, help='sine frequency [Hz]')
    utm.add_argument('--cycles', type=int, default=None, help='cycles to run (default 10; step: 10 s each)')
    utm.add_argument('--profile', default=None, help='CSV with time_s, force_N for --waveform profile')
    _add_common_run_options(utm)
    export = sub.add_parser('export', help="write a bag's signals as one wide CSV table (SI units)")
    export.add_argument('bag', type=Path, help='the bag folder')
    export.add_argument('--csv', type=Path, default=None, help='the CSV file to write')
    export.add_argument('--foxglove', type=Path, default=None, help='an MCAP file of per-sample JSON channels')
    export.add_argument(
        '--display-rate-hz', type=float, default=None, help='--foxglove: samples kept per second (default: all)'
    )
    report = sub.add_parser('report', help="a bag's paper-style tables, and its plots as PNG with --out")
    report.add_argument('bag', type=Path, help='the bag folder')
    report.add_argument('--out', type=Path, default=None, help='folder for the PNG plots')
    lab = sub.add_parser('import', help='turn a lab measurement (CSV, SI units) into a bag')
    lab.add_argument('csv', type=Path, help='CSV with time_s and any of force_N, displacement_m, voltage_V, current_A')
    lab.add_argument('--out', type=Path, required=True, help='the bag folder to write (must not exist)')
    lab.add_argument('--period-s', type=float, default=None, help='excitation period, for per-cycle figures')
    paper = sub.add_parser('paper', help="run the sweeps behind the paper's tables and print them beside its values")
    paper.add_argument('--quick', action='store_true', help='fewer cycles and seeds')
    paper.add_argument('--out', type=Path, default=Path('runs/paper'), help='folder for the efficiency maps PNG')
    circuits = sub.add_parser('circuits', help='every harvesting circuit at its optimum, on the UTM grid and roads A-E')
    circuits.add_argument('--quick', action='store_true', help='a few UTM cells and 10 s roads')
    circuits.add_argument('--out', type=Path, default=Path('runs/circuits'), help='folder for the plots')
    sweep = sub.add_parser(
        'sweep', help='run a study (grid and Monte Carlo axes) on a Dask cluster into a Parquet dataset'
    )
    sweep.add_argument('study', type=Path, nargs='?', help='the study file (YAML; see config/study_example.yaml)')
    sweep.add_argument('--out', type=Path, default=None, help='the folder of the Parquet dataset')
    sweep.add_argument('--scheduler', default=None, help='tcp://HOST:PORT of a running Dask cluster (default: local)')
    sweep.add_argument('--workers', type=int, default=None, help='local cluster: worker processes (default: cores)')
    sweep.add_argument('--resume', action='store_true', help='go on with the study in --out: skip stored cells')
    sweep.add_argument('--batch-size', type=int, default=None, help='cells per Dask task (default: from the count)')
    sweep.add_argument('--summary', type=Path, default=None, metavar='DIR', help="print a stored study's summary")
    sweep.add_argument('--figure', action='append', default=None, help='--summary: a report figure to summarise')
    sweep.add_argument('--heatmap', type=_names, default=None, help='--summary: X,Y, the grid axes of the heat map')
    sweep.add_argument('--no-plots', action='store_true', help='--summary: the tables only')
    replay = sub.add_parser('replay', help='drive a fresh bench from a bag (its road, or its force)')
    replay.add_argument('bag', type=Path, help='the bag folder to replay')
    replay.add_argument('--topics', nargs='+', default=None, help='the source topic: /road/height or /stack/force')
    replay.add_argument('--record', type=Path, default=None, help='record the replay into this new bag')
    replay.add_argument('--report-json', type=Path, default=None, help='write the report as JSON here')
    replay.add_argument('--domain-id', type=int, default=None, help='ROS domain of the node bench (default: random)')
    replay.add_argument('--timeout-s', type=float, default=10.0, help='a node silent this long fails the run [s]')
    replay.add_argument('--log-dir', type=Path, default=None, help='node logs (default: a temporary folder)')
    replay.add_argument('--profile-dir', type=Path, default=None, help='every node writes a cProfile of its run here')
    replay.add_argument('--external', type=_names, default=(), help='NAME[,NAME...]: your own nodes stand in')
    replay.add_argument('--engine', choices=('nodes', 'composed'), default='nodes', help='how to run the nodes')
    _add_live_options(replay)
    ident = sub.add_parser('identify', help="fit the stack's parameters to UTM runs (eq. 17)")
    ident.add_argument('bags', type=Path, nargs='+', help='bags with /stack/force and /daq/measured')
    ident.add_argument('--validate', type=Path, nargs='*', default=[], help='held-out bags to check the fit on')
    ident.add_argument('--operators', type=int, default=3, help='number of play operators')
    ident.add_argument('--fit', default='b,T,r,w', help='what to fit, from b, T, r, w, C, k')
    ident.add_argument('--load-kohm', type=float, default=None, help='load resistance, if the bags do not say')
    ident.add_argument(
        '--current-only',
        action='store_true',
        help='fit the current alone (eq. 17 without its displacement term), e.g. when the stroke was not measured',
    )
    ident.add_argument('--out', type=Path, default=None, help='write the parameters as a transducer YAML')
    ident.add_argument('--plot', type=Path, default=None, help='folder for the measured-vs-model plot')
    return parser


def _command_identify(args: argparse.Namespace) -> int:
    from .identify_cli import run_identify

    fit = tuple(part.strip() for part in args.fit.split(',') if part.strip())
    print(
        run_identify(
            args.bags, args.validate, args.operators, fit, args.out, args.plot, args.load_kohm, args.current_only
        )
    )
    return 0


def _replay_config(stored: dict[str, object], topic: str) -> RunConfig:
    """The run a bag recorded, as a `RunConfig` (an imported measurement replays as a UTM run)."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(RunConfig)}
    known: dict[str, object] = {k: v for k, v in stored.items() if k in fields and v is not None}
    known['scenario'] = 'road' if topic == '/road/height' else 'utm'
    for key in ('road_profile', 'profile'):
        known.pop(key, None)  # the player is the source; these only described the original one
    if isinstance(stored.get('stack'), dict):
        known['stack'] = stack_from_dict(stored['stack'])  # type: ignore[arg-type]
    if stored.get('scenario') == 'measurement' or known.get('waveform') == 'profile':
        known['waveform'] = 'sine'  # the monitor's period is set from the bag below
    return RunConfig(**known)  # type: ignore[arg-type]


def _command_replay(args: argparse.Namespace) -> int:
    from ..bag import read_frame_topics
    from .report import stored_report_and_config

    topics = args.topics or []
    if len(topics) > 1 or (topics and topics[0] not in REPLAYABLE):
        msg = f'replay drives a bench from one source topic: {" or ".join(REPLAYABLE)}'
        raise ParameterError(msg)
    _refuse_existing_bag(args.record)
    frames = read_frame_topics(args.bag, set(topics or REPLAYABLE))
    topic = topics[0] if topics else next((t for t in REPLAYABLE if t in frames), '')
    if topic not in frames:
        msg = f'{args.bag}: records no {topic or " or ".join(REPLAYABLE)} frames to replay'
        raise InputFileError(msg)
    _, stored = stored_report_and_config(args.bag)
    config = _replay_config(stored, topic)
    overrides = config.node_overrides()
    overrides.pop(SOURCE_OF[config.scenario], None)
    overrides['player'] = {'bag_path': str(args.bag.resolve()), 'topic': topic}
    if stored.get('scenario') == 'measurement':
        period = stored.get('period_s')
        overrides['efficiency_monitor'] = {'period_s': float(period) if period else 0.0}  # type: ignore[arg-type]
    runner = BenchRunner(
        config.scenario,
        overrides,
        bag=args.record,
        config_json=json.dumps(json_safe({**config.to_dict(), 'replayed_from': str(args.bag), 'topic': topic})),
        domain_id=args.domain_id,
        log_dir=args.log_dir,
        profile_dir=args.profile_dir,
        timeout_s=args.timeout_s,
        progress=_progress_bar,
        total_frames=len(frames[topic]),
        source='player',
        external=args.external,
        live=_live(args),
        frame_size=frames[topic][0].n_samples,
        sample_rate_hz=1.0 / frames[topic][0].period_s,
        composed=args.engine == 'composed',
    )
    outcome = _run_with_externals(runner)
    _print_warnings(outcome.warnings)
    _tidy_logs(outcome, args.log_dir)
    report = node_run_report(config, outcome, args.record, f'{args.engine} (replay)')
    report['replayed_from'] = str(args.bag)
    print(f'replay of {args.bag} ({topic})')
    _print_run_report(report, args.report_json)
    return 0


def _command_paper(args: argparse.Namespace) -> int:
    import time

    from .paper import run_paper

    started = time.perf_counter()
    print(run_paper(args.quick, args.out))
    print(f'paper sweep done in {time.perf_counter() - started:.1f} s')
    return 0


def _command_sweep(args: argparse.Namespace) -> int:
    if args.summary is not None:
        if args.study is not None or args.out is not None:
            msg = 'sweep --summary DIR reads a stored study: give no STUDY and no --out with it'
            raise ParameterError(msg)
        if args.heatmap is not None and args.no_plots:
            msg = '--heatmap chooses the axes of a plot that --no-plots leaves out: give one of them'
            raise ParameterError(msg)
        from .sweep_summary import summarize

        text, files = summarize(args.summary, args.figure, args.heatmap, plots=not args.no_plots)
        print(text)
        for path in files:
            print(f'plot written to {path}')
        return 0
    if args.study is None or args.out is None:
        msg = 'sweep needs a STUDY file and --out DIR (or --summary DIR)'
        raise ParameterError(msg)
    if args.scheduler is not None and args.workers is not None:
        msg = "--workers sizes the local cluster; with --scheduler, the cluster's own workers run the cells"
        raise ParameterError(msg)
    from .study import load_study
    from .sweep import run_sweep

    study = load_study(args.study)
    outcome = run_sweep(
        study,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        resume=args.resume,
        batch_size=args.batch_size,
        progress=_SweepProgress(),
        notice=lambda text: print(f'piezo-bench: {text}', file=sys.stderr, flush=True),
    )
    where = args.scheduler or 'a local cluster'
    head = f'study {study.name}: {outcome.cells} cells; {outcome.stored_before} stored before, '
    if outcome.computed or outcome.failed:
        print(
            f'{head}{outcome.computed} computed now on {where} ({outcome.workers} workers, '
            f'up to {outcome.batch_size} cells per task) in {outcome.wall_s:.1f} s'
        )
    else:
        print(f'{head}0 computed now: nothing left to run')
    for line in outcome.failed:
        print(f'piezo-bench: failed: {line}', file=sys.stderr)
    print(f'rows in {args.out} (piezo-bench sweep --summary {args.out})')
    if outcome.failed:
        print(
            f'piezo-bench: error: {len(outcome.failed)} cells failed (not stored; --resume runs them again)',
            file=sys.stderr,
        )
        return 2
    return 0


class _SweepProgress:
    """Cells done, cells per second and time left: a bar on a terminal, a line per tenth otherwise."""

    def __init__(self) -> None:
        self._tenths = 0

    def __call__(self, done: int, total: int, elapsed_s: float) -> None:
        rate = done / elapsed_s if elapsed_s > 0 else 0.0
        left = (total - done) / rate if rate > 0 else math.inf
        text = f'{done}/{total} cells, {rate:.1f} cells/s'
        text += f', {left:.0f} s left' if math.isfinite(left) else ''
        if sys.stderr.isatty():
            width = 30
            filled = round(width * done / total)
            sys.stderr.write(f'\r[{"#" * filled}{"." * (width - filled)}] {text}   ')
            if done >= total:
                sys.stderr.write('\n')
        elif (10 * done) // total > self._tenths:
            self._tenths = (10 * done) // total
            sys.stderr.write(f'piezo-bench: sweep {text}\n')
        sys.stderr.flush()


def _command_import(args: argparse.Namespace) -> int:
    from .lab_import import import_measurement

    summary = import_measurement(args.csv, args.out, period_s=args.period_s)
    print(
        f'{args.out}: {summary["samples"]} samples at {summary["sample_rate_hz"]:g} Hz '
        f'({", ".join(summary["channels"])}) in {summary["frames"]} frames'  # type: ignore[arg-type]
    )
    return 0


def _command_report(args: argparse.Namespace) -> int:
    from .report import report_bag

    stored, config, files = report_bag(args.bag, args.out)
    scenario = config.get('scenario', 'measurement')
    print(f'{args.bag}: {scenario} run')
    planned = config.get('duration_s')
    if stored is not None and stored.get('ideal') is None and scenario in ('road', 'utm') and planned:
        held = float(stored.get('duration_s', 0.0))
        print(
            f'cut short: the bag holds {held:.6g} s of the {float(planned):.6g} s run and no final report; '
            'the figures are those of its measured signals'
        )
    if stored is None:
        print('no efficiency figures: the bag holds neither a final report nor measured signals')
    else:
        print(format_report({**stored, 'scenario': scenario, 'config': config}, header=False))
    for path in files:
        print(f'plot written to {path}')
    if args.out is None:
        print('plots: give --out DIR to write them')
    return 0


def _command_export(args: argparse.Namespace) -> int:
    from ..bag import export_columns

    if args.csv is None and args.foxglove is None:
        msg = 'export needs --csv FILE or --foxglove FILE.mcap (or both)'
        raise ParameterError(msg)
    if args.display_rate_hz is not None and args.foxglove is None:
        msg = '--display-rate-hz thins the --foxglove export: give --foxglove FILE.mcap too'
        raise ParameterError(msg)
    if args.display_rate_hz is not None and not args.display_rate_hz > 0:
        msg = f'--display-rate-hz must be > 0, got {args.display_rate_hz}'
        raise ParameterError(msg)
    for target in (args.csv, args.foxglove):  # before either is written
        if target is not None:
            refuse_existing(target)
    if args.csv is not None:
        table = export_columns(args.bag)
        write_columns(args.csv, table)
        print(f'{args.csv}: {table["time_s"].size} rows, columns {", ".join(table)}')
    if args.foxglove is not None:
        from .foxglove_export import export_foxglove

        counts = export_foxglove(args.bag, args.foxglove, args.display_rate_hz)
        print(f'{args.foxglove}: ' + ', '.join(f'{name} {n}' for name, n in counts.items()))
    return 0


#: The run options whose default is RunConfig's, by their CircuitParams field: given for a
#: circuit that does not have that part, they are refused (the option and the field).
_CIRCUIT_PART_OPTIONS = {
    'load_kohm': 'resistance_ohm',
    'storage_uf': 'storage_f',
    'gamma': 'gamma',
    'inversion_inductance_mh': 'inversion_inductance_h',
    'diode_drop_v': 'diode_drop_v',
    'conversion_efficiency': 'conversion_efficiency',
    'min_swing_n': 'min_swing_n',
}


def _config_from_args(args: argparse.Namespace) -> RunConfig:
    common = {
        'scenario': args.scenario,
        'duration_s': args.duration_s,
        'seed': args.seed,
        'frame_size': args.frame_size,
        'substeps': args.substeps,
        'real_time': args.real_time,
        'stack': read_stack_params(args.stack_params) if args.stack_params is not None else None,
        'circuit': args.circuit,
        'battery_v': args.battery_v,
        'dc_load_kohm': args.dc_load_kohm,
        'sensor_node': args.sensor_node,
    }
    given = {name: getattr(args, name) for name in _CIRCUIT_PART_OPTIONS if getattr(args, name) is not None}
    if args.scenario == 'road':
        config = RunConfig(
            **common, **given, road_class=args.road_class, speed_kmh=args.speed_kmh, road_profile=args.road_profile
        )
    else:
        if args.cycles is not None and args.duration_s is not None:
            msg = "--cycles and --duration-s both set the run's length: give one of them"
            raise ParameterError(msg)
        config = RunConfig(
            **common,
            **given,
            waveform=args.waveform,
            force_kn=args.force_kn,
            frequency_hz=args.frequency_hz,
            cycles=10 if args.cycles is None else args.cycles,
            profile=args.profile,
        )
    _refuse_unused_circuit_options(config, given)
    return config


def _refuse_unused_circuit_options(config: RunConfig, given: dict[str, object]) -> None:
    """A circuit option given for a circuit without that part would be ignored: refuse it, by name."""
    params = config.circuit_params()
    used = params.used_fields()
    for name, field in _CIRCUIT_PART_OPTIONS.items():
        if name not in given or field in used:
            continue
        flag = '--' + name.replace('_', '-')
        circuit = f'--circuit {params.circuit}' if config.circuit is not None else 'the resistor load'
        if name == 'storage_uf' and params.holds_voltage:
            msg = f'{flag} does not apply with --battery-v: the battery holds the storage voltage'
        elif name == 'load_kohm':
            loads = '--battery-v, --dc-load-kohm or --sensor-node'
            msg = f"{flag} is the resistor's; the DC load behind {circuit} is {loads}"
        else:
            users = [c for c in CIRCUITS if field in CircuitParams(circuit=c).used_fields()]
            msg = f'{flag} does not apply to {circuit}; it is for --circuit {_either(users)}'
        raise ParameterError(msg)


def _either(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ', '.join(names[:-1]) + ' or ' + names[-1]


def _progress_bar(fraction: float) -> None:
    if not sys.stderr.isatty():
        return
    width = 40
    filled = round(width * fraction)
    sys.stderr.write(f'\r[{"#" * filled}{"." * (width - filled)}] {100 * fraction:5.1f} %')
    if fraction >= 1.0:
        sys.stderr.write('\n')
    sys.stderr.flush()


def _refuse_existing_bag(bag: Path | None) -> None:
    """Fail before anything runs if the bag to write exists (a bag is never overwritten) or
    cannot be made there; the folder is made and removed again to find out."""
    if bag is None:
        return
    if bag.exists():
        msg = f'{bag}: exists already; not overwriting a bag'
        raise InputFileError(msg)
    try:
        bag.mkdir(parents=True)
        bag.rmdir()
    except OSError as exc:
        msg = f'{bag}: cannot create the bag folder ({exc.strerror or exc})'
        raise InputFileError(msg) from None


def _add_live_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--live', action='store_true', help='serve the run to Foxglove while it goes (live_view)')
    parser.add_argument('--live-host', default='127.0.0.1', help='address of the live view server')
    parser.add_argument('--live-port', type=int, default=8765, help='port of the live view server')


def _live(args: argparse.Namespace) -> dict[str, object] | None:
    if not args.live:
        return None
    if not 1 <= args.live_port <= 65535:
        msg = f'--live-port must be a TCP port (1-65535), got {args.live_port}'
        raise ParameterError(msg)
    return {'host': args.live_host, 'port': args.live_port}


def _names(text: str) -> tuple[str, ...]:
    return tuple(name.strip() for name in text.split(',') if name.strip())


def _tidy_logs(outcome: RunOutcome, asked: Path | None) -> None:
    """A run that went well leaves no temporary log folder behind (one per run piles up in
    /tmp); its logs stay where the user asked for them (``--log-dir``), or when it warned."""
    if asked is None and not outcome.warnings:
        shutil.rmtree(outcome.log_dir, ignore_errors=True)


def _run_with_externals(runner: BenchRunner) -> RunOutcome:
    """Run, first telling the user how to start each outside node (on stderr: the report is stdout)."""
    for name in runner.external:
        print(
            f'piezo-bench: waiting up to {runner.timeout_s:g} s for your node {name} on ROS domain '
            f'{runner.domain_id}; start it as:\n  {runner.external_command(name)}',
            file=sys.stderr,
            flush=True,
        )
    return runner.run()


def _print_warnings(warnings: list[str]) -> None:
    for text in warnings:
        print(f'piezo-bench: warning: {text}', file=sys.stderr, flush=True)


def _run_nodes(config: RunConfig, args: argparse.Namespace) -> dict[str, object]:
    runner = BenchRunner(
        config.scenario,
        config.node_overrides(),
        bag=args.bag,
        bag_storage=args.storage,
        config_json=json.dumps(json_safe(config.to_dict())),
        domain_id=args.domain_id,
        log_dir=args.log_dir,
        profile_dir=args.profile_dir,
        timeout_s=args.timeout_s,
        progress=_progress_bar,
        total_frames=config.total_frames(),
        external=args.external,
        live=_live(args),
        frame_size=config.frame_size,
        sample_rate_hz=config.sample_rate_hz,
        composed=args.engine == 'composed',
    )
    outcome = _run_with_externals(runner)
    _print_warnings(outcome.warnings)
    _tidy_logs(outcome, args.log_dir)
    return node_run_report(config, outcome, args.bag, args.engine)


def node_run_report(
    config: RunConfig, outcome: RunOutcome, bag: Path | None, engine: str = 'nodes'
) -> dict[str, object]:
    """The report of a node-bench run (``engine`` nodes or composed), as ``--report-json`` writes it."""
    report = report_dict(config, engine, outcome.report, outcome.run_wall_s)
    report['startup_s'] = outcome.startup_s
    report['command_wall_time_s'] = outcome.total_wall_s
    report['harvested_J'] = outcome.report.get('harvested_J')
    report['log_dir'] = str(outcome.log_dir) if outcome.log_dir.exists() else None  # kept: see _tidy_logs
    if bag is not None:
        report['bag'] = str(bag)
    return report


def _command_run(args: argparse.Namespace) -> int:
    config = _config_from_args(args)
    _refuse_existing_bag(args.bag)
    if args.engine == 'inprocess':
        if args.external or args.live:
            option = 'external' if args.external else 'live'
            msg = f'--{option} is a node of the node bench: it needs --engine nodes or composed'
            raise ParameterError(msg)
        result, report = run_inprocess(config, keep_signals=args.bag is not None)  # a bag needs them all
        if args.bag is not None:
            from .result_bag import write_result_bag

            write_result_bag(
                args.bag,
                result.signals,
                json_safe(result.report.to_dict()),
                json_safe(config.to_dict()),
                config.frame_size,
            )
            report['bag'] = str(args.bag)
    else:
        report = _run_nodes(config, args)
    _print_run_report(report, args.report_json)
    return 0


def _print_run_report(report: dict[str, object], report_json: Path | None) -> None:
    """Print a run's report (with the whole command's time, from the interpreter's start) and
    where its bag went; write it as JSON when asked, first: a reader that stops reading the
    printout early (``| head``) must not cost the file."""
    command_s = process_age_s()
    report['command_wall_time_s'] = command_s
    duration_s = float(report['duration_s'])  # type: ignore[arg-type]
    report['command_real_time_factor'] = duration_s / command_s if command_s > 0 else math.inf
    if report_json is not None:
        report_json.parent.mkdir(parents=True, exist_ok=True)
        report_json.write_text(json.dumps(json_safe(report), indent=2) + '\n', encoding='utf-8')
    print(format_report(report))
    if report.get('bag'):
        print(f'bag written to {report["bag"]}')
    if report_json is not None:
        print(f'report written to {report_json}')


_IMPORTED = time.monotonic()


def process_age_s() -> float:
    """Seconds since this process started (the interpreter's start, not this module's import).

    From ``/proc/self/stat`` (its start in clock ticks since boot) and ``/proc/uptime``;
    elsewhere, the time since this module was imported.
    """
    try:
        stat = Path('/proc/self/stat').read_text().rpartition(')')[2].split()
        started = int(stat[19]) / os.sysconf('SC_CLK_TCK')
        uptime = float(Path('/proc/uptime').read_text().split()[0])
        return max(uptime - started, time.monotonic() - _IMPORTED)
    except (OSError, ValueError, IndexError):
        return time.monotonic() - _IMPORTED


def _interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _long_options(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Every command's options by their destination: ``{'storage_uf': '--storage-uf', ...}``."""
    found: dict[str, str] = {}
    for action in parser._actions:  # argparse keeps a parser's actions there
        if isinstance(action, argparse._SubParsersAction):
            for command in action.choices.values():
                found.update(_long_options(command))
        else:
            longs = [o for o in action.option_strings if o.startswith('--')]
            if longs:
                found[action.dest] = longs[0]
    return found


#: The core's names for what an option of another name sets.
_CORE_NAMES = {'n_operators': 'operators'}


def _as_typed(message: str, args: argparse.Namespace, options: dict[str, str]) -> str:
    """A parameter error in the words of the command line: ``storage_uf must be > 0, got 0.0``
    reads ``--storage-uf must be > 0, got 0.0`` where the value came from that option (typed
    whole or abbreviated); an error of a study's YAML keeps the field's name."""
    name, _, rest = message.partition(' ')
    name = _CORE_NAMES.get(name, name)
    option = options.get(name)
    return f'{option} {rest}' if rest and option and getattr(args, name, None) is not None else message


#: The DDS domains (Fast DDS derives its ports from the id; above 232 they pass 65535).
MAX_DOMAIN_ID = 232


def _check_bench_options(args: argparse.Namespace) -> None:
    """The node bench's own options, before anything starts (DDS would fail on them later,
    with a traceback or in its own words)."""
    domain = getattr(args, 'domain_id', None)
    if domain is not None and not 0 <= domain <= MAX_DOMAIN_ID:
        msg = f'--domain-id must be a ROS domain in [0, {MAX_DOMAIN_ID}], got {domain}'
        raise ParameterError(msg)
    timeout = getattr(args, 'timeout_s', None)
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0.0):
        msg = f'--timeout-s must be a finite number > 0, got {timeout}'
        raise ParameterError(msg)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # explicit, so that SIGINT and SIGTERM stop the bench cleanly even when this process
    # was started with SIGINT ignored (a background job of a script, nohup); the caller's
    # handlers are back when main returns (main is also called as a library function)
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        _check_bench_options(args)
        return _command(args, parser)
    except ParameterError as exc:
        print(f'piezo-bench: error: {_as_typed(str(exc), args, _long_options(parser))}', file=sys.stderr)
        return 2
    except (InputFileError, BenchError, BagError, PackageDataError, SweepError) as exc:
        print(f'piezo-bench: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('piezo-bench: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a program that stopped reading
        sys.stderr.close()
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _command_circuits(args: argparse.Namespace) -> int:
    import time

    from .circuits_study import run_circuits

    started = time.perf_counter()
    print(run_circuits(args.quick, args.out))
    print(f'circuits study done in {time.perf_counter() - started:.1f} s')
    return 0


_COMMANDS = {
    'run': _command_run,
    'circuits': _command_circuits,
    'export': _command_export,
    'report': _command_report,
    'import': _command_import,
    'paper': _command_paper,
    'sweep': _command_sweep,
    'replay': _command_replay,
    'identify': _command_identify,
}


def _command(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    command = _COMMANDS.get(args.command)
    if command is None:
        parser.error(f'unknown command {args.command!r}')
    return command(args)


if __name__ == '__main__':
    sys.exit(main())
