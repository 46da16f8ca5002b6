"""efficiency_monitor: what MODEL.md section 5 defines, live and as the final report.

Ideal figures from the stack's exact step energies (``/stack/energy``) and the load's power
(``/load/current``); measured figures from ``/daq/measured`` with Simpson's rule. Live
running means go out on ``/efficiency`` (diagnostic_msgs); after the source's last frame
the whole report goes out once, as JSON, on the latched ``/efficiency/report``.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import String, UInt64

from ..contract import TOPICS, parse_law, split_law
from ..core.efficiency import IdealSignals, MeasuredSignals, circuit_report, efficiency_report
from ..core.params import CircuitParams
from ..frames import Frame, FrameJoiner
from ..jsonio import json_safe
from .bench_node import BenchNode
from .lifecycle import run_node
from .qos import topic_qos

__all__ = ['EfficiencyMonitorNode', 'main']

IDEAL_CHANNELS = TOPICS['/stack/energy'].channel_names
#: what the lab's power figures need of /daq/measured (MODEL.md section 5)
MEASURED_CHANNELS = ('force_N', 'velocity_m_per_s', 'voltage_V', 'current_A')


class EfficiencyMonitorNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('efficiency_monitor', **kwargs)
        period = float(self._declare('period_s', 0.0, 'excitation period, 0 for stochastic runs [s]', (0.0, 1e6)))
        self.period_s = period if period > 0.0 else None
        self.use_measured = bool(self._declare('use_measured', True, 'also report figures from /daq/measured'))
        self.diagnostic_every = int(
            self._declare('diagnostic_every', 10, 'frames between /efficiency messages', (1, 10**6))
        )
        self.joiner: FrameJoiner | None = None  # made once the harvester's law says its inputs
        self.circuit: CircuitParams | None = None
        self._storage_first: Frame | None = None
        self._storage_last: Frame | None = None
        self.create_subscription(String, '/load/law', self._on_law, topic_qos('/load/law'))
        self._chunks: dict[str, list[np.ndarray]] = {
            name: [] for name in (*IDEAL_CHANNELS, 'power_W', 'energy_J', *(f'm_{c}' for c in MEASURED_CHANNELS))
        }
        self._period: float | None = None
        self._total_frames: int | None = None
        self._report_sent = False
        self._live_is_current = False  # the last running figures published are those of the latest frame
        self.enable_credits()
        self.diag_pub = self.create_publisher(DiagnosticArray, '/efficiency', topic_qos('/efficiency'))
        self.report_pub = self.create_publisher(String, '/efficiency/report', topic_qos('/efficiency/report'))
        self.create_subscription(UInt64, '/bench/end', self._on_end, topic_qos('/bench/end'))
        self._sums = np.zeros(3)  # ideal E_mec net, E_mec in, E_ele so far
        self._samples = 0
        self._t_last = 0.0

    def _on_law(self, msg: String) -> None:
        try:
            law, run = split_law(parse_law(msg.data))
            self.refuse_other_run('/load/law', run)
            circuit = CircuitParams(**law)  # type: ignore[arg-type]
        except (ValueError, TypeError) as exc:
            self.fail(f'load law rejected: {exc}')
        if self.joiner is not None:
            return
        self.circuit = circuit
        topics = ['/stack/energy', '/load/current'] + (['/daq/measured'] if self.use_measured else [])
        topics += [] if self.circuit.is_resistive else ['/harvester/storage']
        joiner = FrameJoiner(tuple(topics), self._on_frames)
        self.joiner = joiner
        for topic in topics:
            self.subscribe_frames(topic, lambda frame, topic=topic: joiner.add(topic, frame), polled=True)

    def _on_frames(self, sequence: int, frames: dict[str, Frame]) -> None:
        energy = frames['/stack/energy']
        storage = frames.get('/harvester/storage')
        if storage is not None:
            self._storage_first = self._storage_first or storage
            self._storage_last = storage
        load = frames['/load/current']
        if self._period is None:
            self._period = energy.period_s
        for name in IDEAL_CHANNELS:
            self._chunks[name].append(energy.channel(name))
        self._chunks['power_W'].append(load.channel('power_W'))
        self._chunks['energy_J'].append(load.channel('energy_J'))
        if self.use_measured:
            measured = frames['/daq/measured']
            for name in MEASURED_CHANNELS:
                self._chunks[f'm_{name}'].append(measured.channel(name))
        mech = energy.channel('mechanical_J')
        self._sums += [mech.sum(), np.maximum(mech, 0.0).sum(), energy.channel('electrical_J').sum()]
        self._samples += energy.n_samples
        self._t_last = energy.t0_s + (energy.n_samples - 1) * energy.period_s
        self.last_sequence = sequence
        self.send_credit(sequence)
        self._live_is_current = sequence % self.diagnostic_every == 0
        if self._live_is_current:
            self._publish_live()
        self._maybe_finish()

    def _publish_live(self) -> None:
        elapsed = max(self._t_last, 1e-12)
        net, mec_in, ele = self._sums / elapsed
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name='piezo_bench: efficiency',
            message=f'eta_NP {100 * ele / mec_in:.3f} %' if mec_in > 0 else 'no mechanical input yet',
            hardware_id='pe_stack',
            values=[
                KeyValue(key='sim_time_s', value=f'{self._t_last:.3f}'),
                KeyValue(key='P_ele_W', value=f'{ele:.6e}'),
                KeyValue(key='P_mec_in_W', value=f'{mec_in:.6e}'),
                KeyValue(key='P_mec_net_W', value=f'{net:.6e}'),
                KeyValue(key='eta_NP', value=f'{ele / mec_in:.6e}' if mec_in > 0 else 'nan'),
            ],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _on_end(self, msg: UInt64) -> None:
        self._total_frames = int(msg.data)
        self._maybe_finish()

    def _maybe_finish(self) -> None:
        if self._report_sent or self._total_frames is None or self.joiner is None:
            return
        if self.joiner.next_sequence < self._total_frames:
            return
        report = self.build_report()
        self.report_pub.publish(String(data=json.dumps(json_safe(report))))
        self._report_sent = True
        if not self._live_is_current:  # the running figures of the end, once
            self._publish_live()
        self.get_logger().info('final efficiency report published')

    def build_report(self) -> dict[str, Any]:
        h = float(self._period or 1e-3)
        data = {name: np.concatenate(chunks) if chunks else np.zeros(0) for name, chunks in self._chunks.items()}
        ideal = IdealSignals(
            sample_period_s=h,
            mechanical_power=data['p_mec_W'],
            electrical_power=data['power_W'],
            step_mechanical_J=data['mechanical_J'],
            step_electrical_J=data['electrical_J'],
            step_damping_J=data['damping_J'],
            step_hysteresis_J=data['hysteresis_J'],
        )
        measured = None
        if self.use_measured:
            measured = MeasuredSignals(
                h, data['m_force_N'], data['m_velocity_m_per_s'], data['m_voltage_V'], data['m_current_A']
            )
        report = efficiency_report(ideal, measured, self.period_s, data['stored_J']).to_dict()
        report['harvested_J'] = float(data['energy_J'][-1]) if data['energy_J'].size else 0.0
        if self.circuit is not None:
            report['circuit'] = self._circuit_report(report['duration_s'], float(np.sum(data['electrical_J'])))
        return report

    def _circuit_report(self, duration_s: float, electrical_j: float) -> dict[str, Any]:
        assert self.circuit is not None
        first, last = self._storage_first, self._storage_last
        if self.circuit.is_resistive or first is None or last is None:  # the resistor takes it all
            return circuit_report(self.circuit, duration_s, electrical_j, electrical_j, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

        def end(frame: Frame, channel: str, index: int) -> float:
            return float(frame.channel(channel)[index])

        inductance = self.circuit.inversion_inductance_h
        return circuit_report(
            self.circuit,
            duration_s,
            electrical_j=electrical_j,
            dc_load_j=end(last, 'dc_load_J', -1),
            diodes_j=end(last, 'diodes_J', -1),
            switch_j=end(last, 'switch_J', -1),
            storage_change_j=end(last, 'storage_J', -1) - end(first, 'storage_J', 0),
            inductor_change_j=0.5
            * inductance
            * (end(last, 'inductor_current_A', -1) ** 2 - end(first, 'inductor_current_A', 0) ** 2),
            storage_voltage_v=end(last, 'storage_voltage_V', -1),
            sensor_wakes=end(last, 'sensor_wakes', -1),
        )


def main(args: list[str] | None = None) -> int:
    return run_node(EfficiencyMonitorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
