"""Embedding pug in a program: load knowledge, read percepts, run cycles, read the results.

    python examples/embed.py
"""

from pathlib import Path

import pug_agent as pug

ROOT = Path(__file__).resolve().parent.parent
kb = pug.load(ROOT / "knowledge" / "robot2d")
percepts = pug.read_percepts(ROOT / "knowledge" / "robot2d" / "scenes" / "table1.percepts.lisp")

agent = pug.Agent(kb)  # threshold=0.5 by default
result = agent.step(percepts, pug.parse_intentions("(move-to R1 O3) (turn-to R1 O3)"))

for belief in result.beliefs:  # held beliefs, as entities with a veracity
    print(belief)
for goal in result.goals:  # instances worth reaching that are not held
    print("goal", goal.key, "utility", goal.utility)
for intention in result.intentions:
    print(intention.intention, "applicable" if intention.applicable else "-", round(intention.activation, 3))
print("controls", result.controls)  # {(type, id): {attribute: value}}

# mental simulation: feed the predictions back as the next percepts
for _ in range(10):
    result = agent.step(result.next_percepts)
o3 = next(e for e in result.next_percepts if e.id == "O3")
print("distance to O3 after 11 cycles:", round(float(o3.attrs["distance"]), 3))
