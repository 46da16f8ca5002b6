"""The core's compiled inner loops, loaded from where the install put them.

`_kernels` holds their numba sources. An install (pip, a wheel, colcon; the README's set-up
too) compiles them ahead of time into the extension module `_compiled_kernels` (setup.py
through `piezo_bench.core._ahead_of_time`): loading it imports no numba and compiles
nothing, so a run's first result comes at the cost of numpy's import. Without it (the
checkout on ``sys.path``, a numba without ``numba.pycc``, no C compiler at build time) or
when it was built from other sources than the ones beside it (an edited checkout), numba
compiles the same sources at their first use and caches them. Both are the same LLVM code
for the same operations, not reordered (no fastmath): the same bits (a test compares them).

``PIEZO_BENCH_KERNELS=jit`` forces numba's JIT (to compare, or to debug the sources).
"""

from __future__ import annotations

import importlib
import os
import zlib
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ['KERNELS', 'filter_df2t', 'kernel_sources_crc', 'run_circuit_steps', 'run_steps']

#: The files whose code the compiled module holds; its build records their CRC-32.
KERNEL_SOURCES = ('_kernels.py', '_circuit_codes.py', '_ahead_of_time.py')  # the last: the signatures
#: The variable that forces numba's JIT when set to ``jit``.
KERNELS_VARIABLE = 'PIEZO_BENCH_KERNELS'


def kernel_sources_crc() -> int:
    """CRC-32 of the kernels' source files as they are beside this module (bytes, in order)."""
    crc = 0
    for name in KERNEL_SOURCES:
        crc = zlib.crc32((Path(__file__).parent / name).read_bytes(), crc)
    return crc


def _load() -> tuple[ModuleType, str]:
    """The compiled module if it is there and built from these sources, else numba's JIT."""
    why = f'{KERNELS_VARIABLE}=jit'
    if os.environ.get(KERNELS_VARIABLE, '') != 'jit':
        try:
            compiled = importlib.import_module(f'{__package__}._compiled_kernels')  # built by setup.py
        except ImportError:
            why = 'not compiled at install'
        else:
            if compiled.sources_crc() == kernel_sources_crc():
                return compiled, 'compiled at install'
            why = 'the compiled module is older than the sources: reinstall to rebuild it'
    from . import _kernels

    return _kernels, f'numba JIT ({why})'


#: How the kernels were loaded: ``compiled at install`` or ``numba JIT (why)``.
_module, KERNELS = _load()

run_steps: Callable[..., None] = _module.run_steps
run_circuit_steps: Callable[..., None] = _module.run_circuit_steps
filter_df2t: Callable[..., Any] = _module.filter_df2t
