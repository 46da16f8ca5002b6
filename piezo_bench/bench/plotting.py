"""PNG figures without a screen: one place for the backend and for saving."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ['pyplot', 'save']


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: it is slow to load)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path``, release it, return the path."""
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
