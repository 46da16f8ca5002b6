"""A harvester of one's own: a plain rclpy node that takes the built-in harvester's place.

It codes against the bench's topic contract (piezo_bench.contract) and frame codec
(piezo_bench.frames) only: the terminal voltage comes in on /stack/voltage, the current,
power and harvested energy go out on /load/current, and the load's port law (a resistor
R: i_p = v_p / R) is announced once, as JSON, on the latched /load/law so that the
transducer can close the electrical port inside every step (and check the current that
comes back against it).

    piezo-bench run road --external harvester --domain-id 42 --timeout-s 60   # terminal 1
    ROS_DOMAIN_ID=42 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \\
        python examples/my_harvester.py --ros-args -r __node:=harvester \\
        --params-file config/road.yaml -p use_sim_time:=true                 # terminal 2

The runner prints the second command, with the parameters file of your install.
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

from piezo_bench.contract import TOPICS, qos_spec
from piezo_bench.frames import CREDIT_WINDOW_FRAMES, Frame, decode_cdr, encode_cdr


def qos(topic: str) -> QoSProfile:
    """The QoS the contract gives ``topic`` (frame topics: kept for the bench's credit window)."""
    spec = qos_spec(TOPICS[topic].qos, window=CREDIT_WINDOW_FRAMES)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE,
    )


class MyHarvester(Node):
    """A resistor R: i = v / R, p = i v, energy by the trapezoidal rule (MODEL.md section 2)."""

    def __init__(self) -> None:
        super().__init__('my_harvester')
        resistance = self.declare_parameter('load.resistance_ohm', 51430.0).value
        self.conductance = 1.0 / resistance
        self.period = 1.0 / self.declare_parameter('sample_rate_hz', 1000.0).value
        self.energy = 0.0
        self.last_power: float | None = None
        law = json.dumps({'circuit': 'resistive', 'resistance_ohm': resistance})
        self.create_publisher(String, '/load/law', qos('/load/law')).publish(String(data=law))
        self.current_pub = self.create_publisher(Float64MultiArray, '/load/current', qos('/load/current'))
        self.create_subscription(Float64MultiArray, '/stack/voltage', self.on_voltage, qos('/stack/voltage'), raw=True)

    def on_voltage(self, raw: bytes) -> None:
        frame = decode_cdr(raw)
        v = frame.channel('voltage_V')
        current = self.conductance * v
        power = current * v
        previous = power[0] if self.last_power is None else self.last_power
        steps = 0.5 * (np.concatenate([[previous], power[:-1]]) + power) * self.period
        energy = self.energy + np.cumsum(steps)
        self.energy, self.last_power = float(energy[-1]), float(power[-1])
        out = Frame.of(frame.sequence, frame.t0_s, frame.period_s, current_A=current, power_W=power, energy_J=energy)
        self.current_pub.publish(encode_cdr(out))


def main() -> None:
    rclpy.init(args=sys.argv)
    node = MyHarvester()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
