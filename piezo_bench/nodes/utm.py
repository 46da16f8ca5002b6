"""utm: the universal test machine's force programme as /stack/force frames; owns sim time."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import ParameterError, ProfileExcitation, SineExcitation, StepExcitation
from ..core.utm import Excitation
from ..csvio import InputFileError, read_columns
from ..frames import Frame
from .lifecycle import run_node
from .parameters import NodeStartupError
from .source import FrameSource

__all__ = ['UtmNode', 'main']


class UtmNode(FrameSource):
    """Force-controlled step / sine / profile excitation (MODEL.md section 3)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('utm', **kwargs)
        waveform = str(self._declare('waveform', 'sine', 'step, sine or profile'))
        force_n = float(self._declare('force_n', 1000.0, 'step force or sine peak force F_max [N]', (0.0, 25e3)))
        min_force_n = float(self._declare('min_force_n', 100.0, 'sine pre-load F_min [N]', (0.0, 25e3)))
        frequency_hz = float(self._declare('frequency_hz', 2.0, 'sine frequency [Hz]', (1e-3, 200.0)))
        hold_s = float(self._declare('hold_s', 5.0, 'step: time under load [s]', (1e-3, 1e4)))
        release_s = float(self._declare('release_s', 5.0, 'step: time released [s]', (1e-3, 1e4)))
        profile_file = str(self._declare('profile_file', '', 'CSV with time_s, force_N (waveform profile)'))
        period_s = float(self._declare('profile_period_s', 0.0, 'profile: period if it repeats (0 = none) [s]'))
        self.excitation: Excitation
        try:
            if waveform == 'step':
                self.excitation = StepExcitation(force_n=force_n, hold_s=hold_s, release_s=release_s)
            elif waveform == 'sine':
                self.excitation = SineExcitation(
                    max_force_n=force_n, frequency_hz=frequency_hz, min_force_n=min_force_n
                )
            elif waveform == 'profile':
                if not profile_file:
                    raise NodeStartupError('waveform profile needs the parameter profile_file')
                cols = read_columns(profile_file, ('time_s', 'force_N'))
                self.excitation = ProfileExcitation(
                    tuple(cols['time_s']), tuple(cols['force_N']), period_s if period_s > 0 else None
                )
                if self.excitation.duration_s + 1e-9 < self.duration_s:
                    msg = f'profile_file {profile_file} covers {self.excitation.duration_s:.3f} s < duration_s'
                    raise NodeStartupError(msg)
            else:
                raise NodeStartupError(f'parameter waveform must be step, sine or profile, got {waveform!r}')
        except (ParameterError, InputFileError) as exc:
            raise NodeStartupError(f'utm: {exc}') from exc
        self.output = self.frame_publisher('/stack/force')

    def produce(self, sequence: int, first_sample: int, n_samples: int) -> Frame:
        t = (first_sample + np.arange(n_samples)) * self.sample_period_s
        return Frame.of(sequence, float(t[0]), self.sample_period_s, force_N=self.excitation.force(t))


def main(args: list[str] | None = None) -> int:
    return run_node(UtmNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
