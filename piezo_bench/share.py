"""Where the package's shared files are: ``package.xml``, ``config/`` and ``launch/``.

Every install puts them in one layout, ROS's ``<prefix>/share/piezo_bench/``:

- a source checkout (the README's editable set-up) *is* that layout: the checkout's root;
- a wheel or ``pip install .`` installs ``setup.py``'s ``data_files`` under the prefix the
  package itself went into (the venv, ``/usr/local``, ``~/.local``);
- a ``colcon build`` does the same under the package's install space, which is the prefix
  the ament index registers for ``piezo_bench``.

`share_dir` looks in that order and takes the first folder that holds ``package.xml``; when
none does, `PackageDataError` names every place it looked. No ROS import: the ament index
is asked only when the other places fail and ``ament_index_python`` is there.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Iterator
from pathlib import Path

__all__ = ['PACKAGE', 'PackageDataError', 'config_dir', 'share_dir', 'share_file']

PACKAGE = 'piezo_bench'
_MODULE_DIR = Path(__file__).resolve().parent  # .../piezo_bench (the Python package)


class PackageDataError(FileNotFoundError):
    """The package's shared files, or one of them, are not installed; the message says where it looked."""


def _checkout_root() -> Path | None:
    root = _MODULE_DIR.parent
    return root if (root / 'setup.py').is_file() else None


def _install_prefix() -> Path | None:
    """``<prefix>`` of ``<prefix>/lib[64]/pythonX.Y/{site,dist}-packages/piezo_bench``."""
    site = _MODULE_DIR.parent
    if site.name not in ('site-packages', 'dist-packages') or site.parent.parent.name not in ('lib', 'lib64'):
        return None
    return site.parent.parent.parent


def _ament_prefix() -> Path | None:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        return None
    try:
        return Path(get_package_prefix(PACKAGE))
    except (PackageNotFoundError, LookupError, ValueError):  # not registered, or no AMENT_PREFIX_PATH
        return None


def _places() -> Iterator[tuple[str, Path | None]]:
    """Each place in turn, lazily: the ament index is asked only if the ones before fail."""
    yield 'the source checkout', _checkout_root()
    prefix = _install_prefix()
    yield 'the install prefix', None if prefix is None else prefix / 'share' / PACKAGE
    prefix = _ament_prefix()
    yield 'the ament index', None if prefix is None else prefix / 'share' / PACKAGE
    yield 'the interpreter prefix', Path(sys.prefix) / 'share' / PACKAGE


@functools.cache
def share_dir() -> Path:
    """The folder holding ``package.xml``, ``config/`` and ``launch/`` of this installation."""
    looked = []
    for label, place in _places():
        if place is not None and (place / 'package.xml').is_file():
            return place
        looked.append(f'{label} ({"none" if place is None else place})')
    msg = f'cannot find the files of {PACKAGE} (package.xml, config/, launch/); looked in ' + ', '.join(looked)
    raise PackageDataError(msg)


def share_file(*parts: str) -> Path:
    """One shared file, e.g. ``share_file('config', 'road.yaml')``; a missing one is named."""
    path = share_dir().joinpath(*parts)
    if not path.is_file():
        msg = f'{"/".join(parts)} is not installed: no {path}'
        raise PackageDataError(msg)
    return path


def config_dir() -> Path:
    """The scenario parameters files (``road.yaml``, ``utm.yaml``) and the Fast DDS profile."""
    return share_dir() / 'config'
