"""The simulator: tracks, the floor texture, the ZED-like stereo camera, the car and the loop.

Import the parts you need (``lib.sim.track``, ``lib.sim.camera``, ``lib.sim.world``...); this
package file imports nothing heavy.
"""
