"""An external sensor driving the pug agent instead of ``pug_sim``.

It uses only Zenoh and msgpack and the contract of ``docs/topics.md``: it
publishes ``pug.percepts`` messages on ``pug/<robot>/percepts`` (each with
this run's own random publisher id and an increasing ``seq``, so the agent
can tell a restarted sensor from a replay) and reads the agent's
``pug.control`` messages on ``pug/<robot>/control``, dropping a control that
is not newer than the last one taken from the same agent.  Here the
"sensor" is a toy robot: a pose in the plane and the objects of the paper's
Table 1 at fixed world positions, seen egocentrically (distance from the
robot's centre, angle in degrees, positive to the left).  It moves by the
controls it receives; the knowledge's controls are per agent state cycle, so
speeds are the control values times the agent's state rate (20 Hz).

    pug agent --listen tcp/127.0.0.1:7447 --no-multicast-scouting &
    python examples/sensor_publisher.py --connect tcp/127.0.0.1:7447 --duration 20

With the secured profile (docs/security.md), the sensor holds a certificate of the ``sim`` role:

    pug secure issue DIR sim --name sensor
    pug agent --config DIR/agent.json5 --listen tls/127.0.0.1:7447 --no-multicast-scouting &
    python examples/sensor_publisher.py --config DIR/sensor.json5 --connect tls/127.0.0.1:7447

Prints one line per second and a final JSON line (``reached``, distance left,
controls received).  Exit 0 when the target was reached.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import sys
import threading
import time

import msgpack
import zenoh

# world positions (x, y, radius, type) of Table 1's objects, the robot at the origin facing +x
OBJECTS = {
    "O1": (2.0, 0.0, 0.4, "obstacle"),
    "O2": (4.0, 1.0, 0.4, "obstacle"),
    "O3": (6.0, 0.0, 0.4, "target"),
}
ROBOT_RADIUS = 0.15
TARGET = "O3"
ARRIVAL_MARGIN = 0.25  # the gap at which the target counts as reached (as the robot2d motive)


class ToyRobot:
    def __init__(self, state_rate: float) -> None:
        self.x = self.y = self.heading = 0.0  # heading in degrees
        self.move_rate = self.turn_rate = 0.0
        self.state_rate = state_rate
        self.lock = threading.Lock()
        self.controls = 0
        self.rejected = 0
        self.stale = 0  # controls not newer than the last taken from their publisher
        self.last_seq: dict[str, int] = {}  # publisher id -> last seq taken
        self.last_control_at = -math.inf

    def on_control(self, sample: zenoh.Sample) -> None:
        try:
            msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            c = msg["controls"]
            move, turn = float(c.get("move-rate", 0.0)), float(c.get("turn-rate", 0.0))
            if msg.get("schema") != "pug.control" or not (math.isfinite(move) and math.isfinite(turn)):
                raise ValueError("not a finite pug.control")
            publisher, seq = str(msg["publisher"]), int(msg["seq"])
        except (ValueError, TypeError, KeyError, AttributeError, msgpack.ExtraData) as exc:
            self.rejected += 1
            print(f"rejected control: {exc}", file=sys.stderr)
            return
        with self.lock:
            if seq <= self.last_seq.get(publisher, -1):  # a replay, or overtaken by a newer one
                self.stale += 1
                return
            self.last_seq[publisher] = seq
            if len(self.last_seq) > 16:  # remember a few publishers, whatever arrives
                del self.last_seq[next(iter(self.last_seq))]
            self.move_rate, self.turn_rate = move, turn
            self.controls += 1
            self.last_control_at = time.monotonic()

    def advance(self, dt: float, control_timeout: float = 0.5) -> None:
        with self.lock:
            if time.monotonic() - self.last_control_at > control_timeout:
                self.move_rate = self.turn_rate = 0.0  # no fresh control: stand still
            v, w = self.move_rate * self.state_rate, self.turn_rate * self.state_rate
        self.heading += w * dt
        h = math.radians(self.heading)
        self.x += v * math.cos(h) * dt
        self.y += v * math.sin(h) * dt

    def percepts(self) -> list[dict[str, object]]:
        out: list[dict[str, object]] = [
            {
                "type": "robot",
                "id": "R1",
                "attributes": {
                    "radius": ROBOT_RADIUS,
                    "move-rate": self.move_rate,
                    "turn-rate": self.turn_rate,
                },
            }
        ]
        for oid, (ox, oy, radius, kind) in OBJECTS.items():
            dx, dy = ox - self.x, oy - self.y
            angle = math.degrees(math.atan2(dy, dx)) - self.heading
            angle = (angle + 180.0) % 360.0 - 180.0
            out.append(
                {
                    "type": "object",
                    "id": oid,
                    "attributes": {
                        "type": kind,
                        "distance": math.hypot(dx, dy),
                        "angle": angle,
                        "radius": radius,
                    },
                }
            )
        return out

    def gap(self, oid: str) -> float:
        ox, oy, radius, _ = OBJECTS[oid]
        return math.hypot(ox - self.x, oy - self.y) - radius - ROBOT_RADIUS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="R1")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    p.add_argument("--config", metavar="FILE", help="a Zenoh configuration to start from (JSON5)")
    p.add_argument("--rate", type=float, default=50.0, help="percepts per second (50)")
    p.add_argument("--state-rate", type=float, default=20.0, help="the agent's state rate (20)")
    p.add_argument("--duration", type=float, default=30.0, help="give up after S seconds (30)")
    args = p.parse_args(argv)

    conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    robot = ToyRobot(args.state_rate)
    prefix = f"pug/{args.robot}"
    publisher = f"sensor-{secrets.token_hex(8)}"  # a new id each run: the agent then sees a restart
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"{prefix}/control", robot.on_control)
        pub = session.declare_publisher(f"{prefix}/percepts")
        period = 1.0 / args.rate
        start = next_t = time.monotonic()
        last_print, seq, reached, collided = start, 0, False, set()
        while time.monotonic() - start < args.duration:
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)  # pacing a publisher, not synchronising a test
            next_t += period
            robot.advance(period)
            payload = {
                "schema": "pug.percepts",
                "version": 1,
                "publisher": publisher,
                "seq": seq,
                "stamp": time.time(),
                "entities": robot.percepts(),
            }
            pub.put(msgpack.packb(payload, use_bin_type=True))
            seq += 1
            collided |= {o for o, spec in OBJECTS.items() if spec[3] == "obstacle" and robot.gap(o) < 0}
            if robot.gap(TARGET) < ARRIVAL_MARGIN:
                reached = True
                break
            if now - last_print >= 1.0:
                last_print = now
                print(
                    f"t={now - start:5.1f}s  x={robot.x:5.2f} y={robot.y:5.2f} heading={robot.heading:6.1f}  "
                    f"gap to {TARGET} {robot.gap(TARGET):.2f}  controls {robot.controls}",
                    flush=True,
                )
        sub.undeclare()
        result = {
            "reached": reached,
            "collisions": sorted(collided),
            "gap": round(robot.gap(TARGET), 4),
            "percepts_sent": seq,
            "controls_received": robot.controls,
            "controls_rejected": robot.rejected,
            "controls_stale": robot.stale,
            "time": round(time.monotonic() - start, 3),
        }
        print(json.dumps(result), flush=True)
    return 0 if reached else 1


if __name__ == "__main__":
    sys.exit(main())
