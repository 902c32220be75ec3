"""pug_sim: the 2-D world of the paper's Figure 1 as a process.

:mod:`pug_sim.world` (world files, the pure transition, percepts, events), :mod:`pug_sim.env`
(Gymnasium-style wrapper), :mod:`pug_sim.node` (the Zenoh process), :mod:`pug_sim.cli` (``pug sim``).
"""
