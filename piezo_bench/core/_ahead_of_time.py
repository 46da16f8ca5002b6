"""Compile `_kernels` ahead of time into the extension module `_compiled_kernels` (numba.pycc).

setup.py calls `compile_kernels_module` from its ``build_ext`` step, so every install (pip,
a wheel, colcon, the editable set-up) holds kernels that load without numba. Each exported
kernel has the one signature its callers use (C-contiguous float64 arrays; the circuits'
actions, levels and modes int64); `piezo_bench.core.kernels` checks the module's
``sources_crc()`` against the sources beside it before it uses it.

The code is numba's own for the generic CPU of the platform (no host-specific
instructions, so a wheel runs on any x86-64), and no fastmath: the JIT's results, bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ['MODULE', 'SIGNATURES', 'compile_kernels_module', 'is_current']

#: The extension's import name, inside ``piezo_bench.core``.
MODULE = '_compiled_kernels'

_F1, _F2, _F3, _F4, _F5 = 'f8[::1]', 'f8[:,::1]', 'f8[:,:,::1]', 'f8[:,:,:,::1]', 'f8[:,:,:,:,::1]'
_I1, _I2, _B2 = 'i8[::1]', 'i8[:,::1]', 'b1[:,::1]'

#: Exported kernel -> its numba signature (the argument order of `_kernels`' definitions).
SIGNATURES = {
    'run_steps': (
        f'void({_F2}, {_F1}, {_F3}, {_F2}, {_F1}, {_F1}, {_F1}, {_F1}, {_F1}, i8, f8, b1,'
        f' {_F1}, {_F2}, {_F2}, {_F2}, {_F1}, {_F1})'
    ),
    'run_circuit_steps': (
        f'void({_F4}, {_F3}, {_F5}, {_B2}, {_F3}, {_I2}, {_I2}, {_I2}, {_I1}, {_F1}, {_F1}, {_F1}, {_F1}, {_F2},'
        f' {_F1}, {_F1}, {_F1}, {_F1}, {_F1}, {_I1}, {_F1}, i8, f8, b1,'
        f' {_F1}, {_F2}, {_F2}, {_F2}, {_F1}, {_F1}, {_I1}, {_F2})'
    ),
    'filter_df2t': f'UniTuple({_F1}, 2)({_F1}, {_F1}, {_F1}, {_F1})',
}


def is_current(built: Path) -> bool:
    """Was the module at ``built`` compiled from the sources beside this file (a re-install)?"""
    import importlib.util

    from .kernels import kernel_sources_crc

    spec = importlib.util.spec_from_file_location(f'{__package__}.{MODULE}', built)
    if not built.is_file() or spec is None or spec.loader is None:
        return False
    try:
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return bool(module.sources_crc() == kernel_sources_crc())
    except Exception:  # any module that does not load and answer is to be compiled again
        return False


def compile_kernels_module(output: Path) -> None:
    """Write the extension module to ``output`` (a file name with the platform's suffix)."""
    import warnings

    from numba.core.errors import NumbaPendingDeprecationWarning
    from numba.pycc import CC  # type: ignore[attr-defined]

    from . import _kernels
    from .kernels import kernel_sources_crc

    with warnings.catch_warnings():
        warnings.simplefilter('ignore', NumbaPendingDeprecationWarning)  # pycc's notice of its successor
        compiler: Any = CC(MODULE, source_module=_kernels)  # type: ignore[no-untyped-call]
    compiler.output_dir = str(output.parent)
    compiler.output_file = output.name
    for name, signature in SIGNATURES.items():
        compiler.export(name, signature)(getattr(_kernels, name).py_func)
    crc = kernel_sources_crc()

    def sources_crc() -> int:
        return crc

    compiler.export('sources_crc', 'i8()')(sources_crc)
    output.parent.mkdir(parents=True, exist_ok=True)
    compiler.compile()
