"""The cascade's levels, one module each, from fast to slow: belief, state, monitor, motion, task.

A level is an object with one ``step`` that reads the :class:`~pug_agent.runtime.board.Board`, does its
work, writes its result back and *returns what it did* (a frozen report).  Levels know nothing of
Zenoh, clocks or tracing: the daemon runs each on its loop, and visitors
(:mod:`pug_agent.runtime.trace`) turn the reports into trace items and events.
"""
