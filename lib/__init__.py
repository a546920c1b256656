"""racecar-il: imitation learning for a small autonomous car, in simulation, on a CPU.

The notebooks import this shared library; see README.md for the map of its modules.
"""
from lib.errors import RacecarError

__all__ = ["RacecarError"]
