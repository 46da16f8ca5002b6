"""Reading the log files of a run's processes (the nodes', the fork server's) for its error messages."""

from __future__ import annotations

from pathlib import Path

__all__ = ['log_lines']


def log_lines(path: Path) -> list[str] | None:
    """The lines of the log at ``path``, without its leading and trailing blank space; None
    where it cannot be read (never written, or gone)."""
    try:
        return path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return None
