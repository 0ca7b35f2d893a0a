"""The offline lab: experiment runner, in-process closed loop, metrics, reports, campaigns.

The top layer: it may import the shared pieces, the onboard runtime and the simulator;
nothing imports it back, and nothing on the vehicle needs it. Its process helpers
(:mod:`auv_lab.processes`: free ports, command lines, children stopped by process group)
serve the experiment runner, the benchmarks and the tests.
"""
