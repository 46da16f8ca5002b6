"""piezo_bench: a ROS 2 virtual test bench for piezoelectric energy harvesting in suspensions."""

__version__ = '0.1.0'
__all__ = ['__version__']
