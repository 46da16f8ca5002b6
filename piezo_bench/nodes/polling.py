"""Polled subscriptions: messages wait in the middleware until the node takes them all at once.

An event-driven subscription wakes its process for every message; on a shared 2-core
machine a wake-up costs far more than the take itself (cold caches, a context switch). A
node that takes the inputs no loop waits on every poll period pays that price once for
several frames.

rclpy has no public way to keep a subscription from the executor, so this class uses three
of its internals, here and nowhere else:

- ``Node._subscriptions``: the list an executor reads when the node is added to it; a
  subscription taken off it is never waited on (``test_polling`` checks it);
- ``Subscription.handle.take_message(msg_type, raw)``: the take an executor does;
- the destroy steps of ``Node.destroy_subscription`` for a subscription not on that list.

`private_api_available` says whether this rclpy still has them; where it does not, the
subscriptions fall back to public API (each message wakes the node and waits in a queue
until `take_all`), which computes the same and is slower. A test fails loudly on an rclpy
that lacks them, so the fallback is never taken silently on the pinned one.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

__all__ = ['PolledSubscriptions', 'private_api_available']


def private_api_available(node: Node) -> bool:
    """This rclpy has what the fast path uses (see the module docstring)."""
    return (
        isinstance(getattr(node, '_subscriptions', None), list)
        and isinstance(getattr(Subscription, 'handle', None), property)
        and callable(getattr(node, 'remove_waitable', None))
    )


class PolledSubscriptions:
    """A node's polled subscriptions; `take_all` hands every waiting message to its callback.

    Must be added to before the node is added to its executor (an executor reads the
    node's subscriptions then). ``private_api``: None to use the fast path where this
    rclpy allows it, False for the public-API fallback.
    """

    def __init__(self, node: Node, private_api: bool | None = None) -> None:
        self._node = node
        self.private_api = private_api_available(node) if private_api is None else private_api
        if private_api is None and not self.private_api:
            node.get_logger().warning('this rclpy lacks what polled inputs use: they fall back to public API, slower')
        self._subscriptions: list[Subscription] = []
        self._queued: deque[tuple[Callable[[bytes], None], bytes]] = deque()  # the fallback's

    def __len__(self) -> int:
        return len(self._subscriptions)

    def add(self, msg_type: Any, topic: str, callback: Callable[[bytes], None], qos: QoSProfile | int) -> Any:
        """Subscribe ``topic``; its serialized messages go to ``callback`` at `take_all`."""
        if not self.private_api:
            sub = self._node.create_subscription(
                msg_type, topic, lambda raw: self._queued.append((callback, raw)), qos, raw=True
            )
            self._subscriptions.append(sub)
            return sub
        sub = self._node.create_subscription(msg_type, topic, callback, qos, raw=True)
        if sub not in self._node._subscriptions or not hasattr(sub, 'event_handlers'):
            msg = 'this rclpy keeps subscriptions differently: polled inputs need PolledSubscriptions updated'
            raise RuntimeError(msg)
        # off the list executors read: never waited on. Its QoS event handlers stay with
        # the node; destroy() ends both
        self._node._subscriptions.remove(sub)
        self._subscriptions.append(sub)
        return sub

    def take_all(self) -> None:
        """Take every message waiting on the polled subscriptions and handle it, in order."""
        if not self.private_api:
            while self._queued:
                callback, raw = self._queued.popleft()
                callback(raw)
            return
        for sub in self._subscriptions:
            _take_waiting(sub)

    def drain(self, subscriptions: list[Subscription]) -> None:
        """Take what waits on ordinary (executor-driven) ``subscriptions`` too, in order, and hand it
        to their callbacks: a node that stops takes what was sent before the stop. Needs the fast
        path's take; with the fallback, what the executor has not delivered stays untaken."""
        if not self.private_api:
            return
        for sub in subscriptions:
            _take_waiting(sub)

    def destroy(self) -> None:
        """Destroy every polled subscription (before the node itself)."""
        for sub in self._subscriptions:
            if not self.private_api:
                self._node.destroy_subscription(sub)
                continue
            for handler in sub.event_handlers:  # what Node.destroy_subscription does for one on its list
                self._node.remove_waitable(handler)
            sub.destroy()
        self._subscriptions.clear()
        self._queued.clear()


def _take_waiting(sub: Subscription) -> None:
    """Take every message waiting on ``sub`` in the middleware, as an executor would, and handle it."""
    handle = sub.handle
    while True:
        with handle:
            taken = handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return
        sub.callback(taken[0])
