"""The kernels compiled at install against numba's JIT of the same sources: the same bits.

`piezo_bench.core.kernels` loads the ahead-of-time module that setup.py builds, or numba's
JIT of `_kernels` where there is none (or it is stale). Every engine result must not depend
on which: each case runs here and in a process that forces the JIT, and the digests of
every signal and figure must be equal.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from piezo_bench.core import kernels

# each case exercises one kernel of the compiled module: the stepping kernel (with the play
# operators), the long runs' filter (a road of more than 2000 samples), and the circuits' one
CASES = {
    'road, resistor': 'simulate_road(duration_s=20.0)',
    'road, sshi_series with the sensor node': (
        "simulate_road(duration_s=5.0, circuit=CircuitParams(circuit='sshi_series', dc_load='sensor'))"
    ),
    'utm sine, sece': "simulate_utm(SineExcitation(1000.0, 2.0), 3.0, circuit=CircuitParams(circuit='sece'))",
    'utm sine, bridge on a battery': (
        'simulate_utm(SineExcitation(1500.0, 4.0), 2.0,'
        " circuit=CircuitParams(circuit='bridge', dc_load='battery', battery_v=20.0))"
    ),
}

_DIGEST = """
import hashlib, json, sys
import numpy as np
from piezo_bench.core import simulate_road, simulate_utm
from piezo_bench.core.params import CircuitParams
from piezo_bench.core.kernels import KERNELS
from piezo_bench.core.utm import SineExcitation

def digest(result):
    h = hashlib.sha256()
    for name in sorted(result.signals):
        h.update(name.encode()); h.update(np.ascontiguousarray(result.signals[name], dtype=np.float64).tobytes())
    figures = {k: v for k, v in vars(result.report).items() if isinstance(v, float)}
    h.update(json.dumps([figures, result.circuit], sort_keys=True, default=repr).encode())
    return h.hexdigest()

print(json.dumps({'kernels': KERNELS, 'digests': [digest(eval(case)) for case in json.loads(sys.argv[1])]}))
"""


def _digests(env: dict[str, str]) -> dict[str, object]:
    done = subprocess.run(
        [sys.executable, '-c', _DIGEST, json.dumps(list(CASES.values()))],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)  # type: ignore[no-any-return]


def test_the_set_up_compiled_the_kernels_ahead_of_time() -> None:
    """The README's set-up (an editable install) builds the module: a run loads it, not numba."""
    assert kernels.KERNELS == 'compiled at install'
    assert Path(kernels._module.__file__).name.startswith('_compiled_kernels.')
    probe = (
        'import sys; import piezo_bench.nodes.transducer, piezo_bench.nodes.quarter_car; '
        'from piezo_bench.core import simulate_road; simulate_road(duration_s=3.0); '
        'print(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "scipy")))'
    )
    env = {k: v for k, v in os.environ.items() if k != kernels.KERNELS_VARIABLE}
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, env=env, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip() == '[]'  # neither the kernel nodes nor the engine import numba or scipy


def test_compiled_and_jit_kernels_give_the_same_bits() -> None:
    env = {k: v for k, v in os.environ.items() if k != kernels.KERNELS_VARIABLE}
    compiled = _digests(env)
    jit = _digests({**env, kernels.KERNELS_VARIABLE: 'jit'})
    assert compiled['kernels'] == 'compiled at install'
    assert jit['kernels'] == f'numba JIT ({kernels.KERNELS_VARIABLE}=jit)'
    compiled_digests: list[str] = compiled['digests']  # type: ignore[assignment]
    jit_digests: list[str] = jit['digests']  # type: ignore[assignment]
    assert len(compiled_digests) == len(CASES)
    assert dict(zip(CASES, compiled_digests, strict=True)) == dict(zip(CASES, jit_digests, strict=True))


def test_a_compiled_module_of_other_sources_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """An edited checkout whose module was built before the edit: numba compiles the new sources."""
    built = kernels.kernel_sources_crc()
    monkeypatch.setattr(kernels, 'kernel_sources_crc', lambda: built + 1)
    module, how = kernels._load()
    assert module.__name__ == 'piezo_bench.core._kernels'
    assert how == 'numba JIT (the compiled module is older than the sources: reinstall to rebuild it)'


def test_the_compiled_module_records_the_sources_it_was_built_from() -> None:
    assert kernels._module.sources_crc() == kernels.kernel_sources_crc()
