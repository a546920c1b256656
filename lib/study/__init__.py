"""The study layer: what the notebooks compute, built on every layer below.

recording (the simulated data sets), grids (closed-loop grids, gain sweep, comparisons), timing
(policy latency, export timings), diagnosis (shadow expert, run-time notes), zoo (the named
models), protocol (the real-data protocol, Table I), analysis, odes, sim_vs_real, plots, report,
run_notebooks.
"""
