"""ament_python build of piezo_bench (colcon) and plain pip install."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'piezo_bench'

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
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')),
        (f'share/{PACKAGE}/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='piezo_bench developers',
    maintainer_email='piezo-bench@example.org',
    description='ROS 2 virtual test bench for piezoelectric energy harvesting in suspensions',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={
        'console_scripts': [
            'piezo-bench = piezo_bench.bench.cli:main',
            *[f'{name} = piezo_bench.nodes.{name}:main' for name in NODES],
        ],
    },
)
