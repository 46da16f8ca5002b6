"""quarter_car: the car on the road; road and stack motion in, the strut's blocked force out.

The stack and the car meet at the strut as two halves of one mechanical port. The car
announces its half on ``/strut/law`` (the strut's spring ``k2`` and damper ``b2``, in series
with the stack) and sends, frame by frame, the strut's *blocked force*
``F_b = k2 (x1 - x2) + b2 (x1' - x2')`` on ``/strut/drive``: what the strut would push on a
stack held at ``x = 0``. The transducer closes ``F = F_b - k2 x - b2 x'`` inside its own step,
so a fast change of the stack's stroke (an inductor ring, a bridge closing) reaches the strut
force, and the switching detector that watches it, at once.

The car in turn carries the stack as the mechanical port law the transducer announces on
``/stack/law`` (mass, damping, open-circuit stiffness), and frame ``k`` uses the stack's
residual force ``T v_t - (T^2/C) x`` of frame ``k - residual_lag_frames``: only the masses
see it late, and they move slowly. The default lag of two frames lets this node compute
frame ``k + 1`` while the transducer works on frame ``k`` (see ``simulate_road_split``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray

from ..core import QuarterCarParams, QuarterCarPlant, StackLaw, StrutLaw, warm_up_kernels
from ..frames import Frame, decode
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import declare_dataclass
from .qos import topic_qos

__all__ = ['QuarterCarNode', 'main']


class QuarterCarNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('quarter_car', **kwargs)
        self.params: QuarterCarParams = declare_dataclass(self, QuarterCarParams, 'car.')
        self.lag = int(self._declare('residual_lag_frames', 2, 'frames the residual force arrives late', (1, 100)))
        # only a recorder reads the car's state; the runner turns it off when nothing records.
        # Not "when a reader is matched": a reader matched late gets the frames from the
        # topic's history, but only those that were published
        self.publish_state = bool(self._declare('publish_car_state', True, 'publish /car/state'))
        self.plant: QuarterCarPlant | None = None
        self._road: dict[int, Frame] = {}
        self._motion: dict[int, Frame] = {}
        self._next = 0
        self.drive_pub = self.frame_publisher('/strut/drive')
        strut = StrutLaw.of(self.params)
        self._strut_pub = self.latch_law(
            '/strut/law', stiffness_n_per_m=strut.stiffness_n_per_m, damping_n_s_per_m=strut.damping_n_s_per_m
        )
        self.state_pub = self.frame_publisher('/car/state')
        # the road is taken when a motion frame comes (the source runs ahead), not on its own
        self.subscribe_frames('/road/height', self._on_road, polled=True)
        self.subscribe_frames('/stack/motion', self._on_motion)
        self.create_subscription(Float64MultiArray, '/stack/law', self._on_law, topic_qos('/stack/law'))
        warm_up_kernels()  # loading the kernels belongs to start-up, not to the first frame

    def _on_law(self, msg: Float64MultiArray) -> None:
        law = decode(msg)
        announced = StackLaw(
            float(law.channel('mass_kg')[0]),
            float(law.channel('damping_n_s_per_m')[0]),
            float(law.channel('stiffness_n_per_m')[0]),
        )
        if self.plant is not None:
            if announced != self.plant.law:
                self.fail(f'the stack changed its port law mid-run ({self.plant.law} -> {announced})')
            return
        self.plant = QuarterCarPlant(self.params, 1.0 / self.sample_rate_hz, announced)
        self._advance()

    def _on_road(self, frame: Frame) -> None:
        if frame.sequence >= self._next:
            self._road[frame.sequence] = frame
            self._advance()

    def _on_motion(self, frame: Frame) -> None:
        if frame.sequence >= self._next - self.lag:
            self._motion[frame.sequence] = frame
            self._advance()

    def _advance(self) -> None:
        if self.plant is None:
            return
        while self._next in self._road and (self._next < self.lag or self._next - self.lag in self._motion):
            k = self._next
            road = self._road.pop(k)
            n = road.n_samples
            residual = (
                np.zeros(n) if k < self.lag else _fit(self._motion.pop(k - self.lag).channel('residual_force_N'), n)
            )
            out = self.plant.advance(road.channel('road_height_m'), residual)
            self.publish_frame(self.drive_pub, Frame.of(k, road.t0_s, road.period_s, blocked_force_N=out.blocked_force))
            if self.publish_state:
                self.publish_frame(
                    self.state_pub,
                    Frame.of(
                        k,
                        road.t0_s,
                        road.period_s,
                        unsprung_displacement_m=out.unsprung_displacement,
                        sprung_displacement_m=out.sprung_displacement,
                    ),
                )
            self.last_sequence = k
            self._next += 1


def _fit(samples: np.ndarray, n: int) -> np.ndarray:
    """The previous frame's samples stand for this frame's (the last frame may be shorter)."""
    if samples.size >= n:
        return samples[:n]
    return np.concatenate([samples, np.full(n - samples.size, samples[-1])])


def main(args: list[str] | None = None) -> int:
    return run_node(QuarterCarNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
