"""Planning over mental simulation: greedy repair motion planning and depth-first task planning.

The planners know nothing of any domain.  They find goals and negative-utility
instances through the cycle's utilities, retrieve intentions by matching skill
``:target`` patterns against those instances, and judge candidates by simulating them.
"""
