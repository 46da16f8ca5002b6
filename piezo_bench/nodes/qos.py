"""The topic contract in rclpy's terms: QoS profiles of its classes, message classes of its types."""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..contract import TOPICS, QosClass, qos_spec
from ..frames import CREDIT_WINDOW_FRAMES

__all__ = ['frame_qos', 'latched_qos', 'message_class', 'qos_profile', 'topic_qos']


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


def message_class(msg_type: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name`` (a topic's ``msg_type`` in the contract)."""
    package, _, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)
