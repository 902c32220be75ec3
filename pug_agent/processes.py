"""Predictions: instances of processes, and the changes they predict.

The cycle's control values are first written onto their entities; every match of a process
(against those percepts and the held beliefs) is a prediction that changes some attributes by
the values of its ``:changes`` expressions.  Changes to one attribute are summed, and adding them
to the percepts gives the percepts expected on the next cycle.  A change is a difference per
cycle, not a rate: the paper's move-relative predicts -0.121 for one cycle at move rate 0.145.
How predictions are computed is the compiler's business (:mod:`pug_agent.compiler`).
"""

from __future__ import annotations

from dataclasses import dataclass

from pug_agent.memory import EntityId

Changes = dict[tuple[str, EntityId], dict[str, float]]


@dataclass
class Prediction:
    process: str
    args: tuple[object, ...]
    changes: Changes
