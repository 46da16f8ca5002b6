"""rclpy QoS profiles of the topic contract's QoS classes (see `piezo_bench.contract.qos_spec`)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..contract import TOPICS, QosClass, qos_spec
from ..frames import CREDIT_WINDOW_FRAMES

__all__ = ['event_qos', 'frame_qos', 'latched_qos', 'qos_profile', 'topic_qos']


def qos_profile(qos: QosClass, window: int = CREDIT_WINDOW_FRAMES) -> QoSProfile:
    spec = qos_spec(qos, window)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE,
    )


def topic_qos(topic: str, window: int = CREDIT_WINDOW_FRAMES) -> QoSProfile:
    """The profile the contract gives ``topic``."""
    return qos_profile(TOPICS[topic].qos, window)


def frame_qos(window: int) -> QoSProfile:
    """Reliable, transient-local, history of at least twice the credit window."""
    return qos_profile('frame', window)


def latched_qos() -> QoSProfile:
    """Reliable, transient-local, the last message only."""
    return qos_profile('latched')


def event_qos() -> QoSProfile:
    """Reliable, volatile, 64 deep: the runner's plumbing (credits, heartbeats)."""
    return qos_profile('event')
