"""An outside harvester that breaks the topic contract, for the boundary-check tests.

Usage: ``python bad_harvester.py MODE --ros-args ...`` with MODE ``skip`` (frame 3 is never
sent), ``channels`` (its current channel is misnamed) or ``nan`` (frame 2's power is NaN).
Otherwise a resistor, as examples/my_harvester.py.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from piezo_bench.frames import Frame, decode_cdr, encode_cdr

KEPT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=512,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class BadHarvester(Node):
    def __init__(self, mode: str) -> None:
        super().__init__('bad_harvester')
        self.mode = mode
        resistance = self.declare_parameter('load.resistance_ohm', 51430.0).value
        self.conductance = 1.0 / resistance
        latched = QoSProfile(depth=1, reliability=KEPT.reliability, durability=KEPT.durability)
        law = String(data=json.dumps({'circuit': 'resistive', 'resistance_ohm': resistance}))
        self.create_publisher(String, '/load/law', latched).publish(law)
        self.pub = self.create_publisher(Float64MultiArray, '/load/current', KEPT)
        self.create_subscription(Float64MultiArray, '/stack/voltage', self.on_voltage, KEPT, raw=True)

    def on_voltage(self, raw: bytes) -> None:
        frame = decode_cdr(raw)
        k = frame.sequence
        if self.mode == 'skip' and k == 3:
            return
        current = self.conductance * frame.channel('voltage_V')
        power = current * frame.channel('voltage_V')
        if self.mode == 'nan' and k == 2:
            power = np.full_like(power, np.nan)
        name = 'current_mA' if self.mode == 'channels' else 'current_A'
        channels = {name: current, 'power_W': power, 'energy_J': np.cumsum(power) * frame.period_s}
        self.pub.publish(encode_cdr(Frame.of(k, frame.t0_s, frame.period_s, **channels)))


if __name__ == '__main__':
    rclpy.init(args=sys.argv)
    node = BadHarvester(sys.argv[1])
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
