"""A Gymnasium-style environment around the pure world (no dependency on gymnasium itself).

``env = Env(state, dt=0.02)``; ``obs, info = env.reset(seed=1)``; ``obs, reward, terminated, truncated,
info = env.step(control)``; ``env.close()``.  An observation is the list of percept entities
(:func:`pug_sim.world.percepts`), with Gaussian noise on ``distance`` and ``angle`` when
``noise=(sigma_distance, sigma_angle)`` is not zero, drawn from a generator seeded by ``reset``: the
same seed and the same controls give the same run.  Reward: +10 on arriving at a target, -20 on each new
collision (as the motives of knowledge/robot2d).  ``terminated`` once a target is reached, ``truncated``
once ``max_time`` simulated seconds have passed.  A control beyond the robot's limits (the world file's
``(limits ...)``) is clamped before it is applied: ``info["applied"]`` is the control applied,
``info["clamped"]`` whether it differs from the one given, and ``clamped`` counts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.memory import Entity
from pug_sim.world import AGENT_RATE, Control, SimEvent, WorldState, arrived, events, percepts, transition

ARRIVAL_REWARD = 10.0
COLLISION_REWARD = -20.0


@dataclass
class Env:
    initial: WorldState
    dt: float = 0.02
    agent_rate: float = AGENT_RATE
    noise: tuple[float, float] = (0.0, 0.0)  # sigma of distance (m) and angle (degrees)
    max_time: float | None = None
    state: WorldState = field(init=False)
    collisions: int = field(init=False, default=0)
    clamped: int = field(init=False, default=0)  # controls beyond the robot's limits, clamped
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if min(self.noise) < 0:
            raise ValueError(f"noise sigmas must be >= 0, got {self.noise}")
        self.state = self.initial
        self._rng = np.random.default_rng()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[list[Entity], dict[str, Any]]:
        self._rng = np.random.default_rng(seed)
        self.state = self.initial
        self.collisions = 0
        self.clamped = 0
        return self.observe(), {"time": self.state.time, "events": []}

    def step(self, control: Control) -> tuple[list[Entity], float, bool, bool, dict[str, Any]]:
        before = self.state
        applied = before.robot.limits.clamp(control)
        clamped = applied != control
        self.clamped += clamped
        self.state = transition(before, applied, self.dt, agent_rate=self.agent_rate)
        happened: list[SimEvent] = events(before, self.state)
        reward = 0.0
        for e in happened:
            if e.kind == "collision":
                self.collisions += 1
                reward += COLLISION_REWARD
            elif e.kind == "arrival":
                reward += ARRIVAL_REWARD
        terminated = bool(arrived(self.state))
        truncated = self.max_time is not None and self.state.time >= self.max_time - 1e-9
        info = {
            "time": self.state.time,
            "events": happened,
            "collisions": self.collisions,
            "applied": applied,
            "clamped": clamped,
        }
        return self.observe(), reward, terminated, truncated, info

    def observe(self) -> list[Entity]:
        seen = percepts(self.state)
        sd, sa = self.noise
        if sd == 0 and sa == 0:
            return seen
        for e in seen:
            if "distance" in e.attrs:
                d = (
                    float(e.attrs["distance"]) + float(self._rng.normal(0.0, sd))
                    if sd
                    else e.attrs["distance"]
                )
                a = (
                    float(e.attrs["angle"]) + float(self._rng.normal(0.0, sa))
                    if sa
                    else float(e.attrs["angle"])
                )
                e.attrs["distance"] = max(0.0, float(d))
                e.attrs["angle"] = (a + 180.0) % 360.0 - 180.0
        return seen

    def close(self) -> None:
        """Nothing to release; here for the Gymnasium contract."""
