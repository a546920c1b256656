"""The simulator: tracks, the floor texture, the ZED-like stereo camera, the car and the loop.

Import the parts you need: ``lib.sim.track`` (and ``segments``, to design one), ``texture``,
``lighting``, ``camera``, ``car``, ``spec`` (RunSpec), ``world`` (World, run_closed_loop),
``observers`` (Observer, FrameKeeper), ``metrics``, ``plots``; this package file imports nothing
heavy. The simulator imports neither lib.data nor lib.control.
"""
