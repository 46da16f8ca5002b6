"""ament_python build of piezo_bench (colcon) and plain pip install."""

import shutil
import sys
from glob import glob
from pathlib import Path

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

PACKAGE = 'piezo_bench'
# the core's kernels, compiled ahead of time from their numba sources (piezo_bench.core.kernels)
# optional: an install without it (no numba.pycc, no C compiler) still works, on the JIT
KERNELS = Extension(f'{PACKAGE}.core._compiled_kernels', sources=[], optional=True)


class BuildExtWithKernels(build_ext):
    """Compiles the kernels with numba.pycc; without numba or a C compiler the install still
    works, and numba compiles the kernels at their first use instead (a warning says so)."""

    def build_extension(self, ext: Extension) -> None:
        if ext is not KERNELS:
            super().build_extension(ext)
            return
        sys.path.insert(0, str(Path(__file__).resolve().parent))  # this source tree's piezo_bench
        try:
            from piezo_bench.core._ahead_of_time import compile_kernels_module, is_current

            target = Path(self.get_ext_fullpath(ext.name)).resolve()
            # the module an earlier build left in this tree (the editable set-up builds in a
            # temporary folder and copies it here): if it holds these sources, it is reused
            in_tree = Path(__file__).resolve().parent.joinpath(*ext.name.split('.')[:-1], target.name)
            if is_current(target):
                pass
            elif in_tree != target and is_current(in_tree):
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(in_tree, target)
            else:
                compile_kernels_module(target)
        except Exception as error:  # any failure leaves the JIT, which still works
            print(
                f'piezo_bench: warning: kernels not compiled at install ({error}); numba compiles them at first use',
                file=sys.stderr,
            )
        finally:
            sys.path.pop(0)


# one executable per node, installed into lib/piezo_bench (colcon) or the venv's bin (pip)
NODES = [
    'road_generator',
    'utm',
    'quarter_car',
    'transducer',
    'harvester',
    'daq',
    'efficiency_monitor',
    'recorder',
    'player',
    'live_view',
    'composed',  # several of the above as components of one process
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    ext_modules=[KERNELS],
    cmdclass={'build_ext': BuildExtWithKernels},
    # ROS's share/ layout, found at run time by piezo_bench.share (checkout, prefix, ament index)
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
    ],
    # What pip must bring; the lower bounds are Ubuntu 24.04's (ROS 2 Jazzy's) packages where
    # they exist. Exact pins for the README's set-up stay in requirements.txt. rclpy and the
    # message packages are not here: they come from a ROS install (or requirements.txt's
    # PyPI wheels), which pip cannot see as distributions.
    install_requires=[
        'numpy>=1.26',
        'scipy>=1.11',
        'numba>=0.59',
        'rosbags>=0.10',
        'PyYAML>=6.0',
        'matplotlib>=3.6',
        'foxglove-sdk>=0.30',
        'dask>=2024.1',
        'distributed>=2024.1',
        'pyarrow>=14',
    ],
    extras_require={'test': ['pytest']},
    zip_safe=False,  # an extension module
    maintainer='piezo_bench developers',
    maintainer_email='piezo-bench@example.org',
    description='ROS 2 virtual test bench for piezoelectric energy harvesting in suspensions',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={
        # the bench fixture for users' own tests (piezo_bench.testing)
        'pytest11': ['piezo_bench = piezo_bench.testing'],
        'console_scripts': [
            'piezo-bench = piezo_bench.bench.cli:main',
            *[f'{name} = piezo_bench.nodes.{name}:main' for name in NODES],
        ],
    },
)
