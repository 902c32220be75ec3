"""The view's channels in a pug log: what ``pug log`` records beside the pug channels.

:class:`McapView` registers the schemas and channels of :func:`pug_agent.view.scene.channels` on the
logger's MCAP writer (``mcap``'s :class:`~mcap.writer.Writer`) and writes the messages that
:class:`~pug_agent.view.scene.SceneView` makes from each message logged, with the same bytes ``pug view``
serves, so a recorded run opens in Foxglove as it looked live.  Their log time is the pug message's,
their publish time the time they speak of.  A failure of the view is counted and logged, and never
stops the logger.
"""

from __future__ import annotations

import logging
from typing import Any

log = logging.getLogger("pug.view")


class McapView:
    """Writes the view of ``robot`` through ``writer``.  Not thread-safe: the logger's writer thread."""

    def __init__(self, writer: Any, robot: str) -> None:
        from pug_agent.view.scene import SceneView, channels  # the Foxglove SDK: loaded when a log is written

        self.writer = writer
        self.scene = SceneView(robot)
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for ch in channels(robot):
            sid = writer.register_schema(ch.schema_name, ch.schema_encoding, ch.schema)
            self._channels[ch.topic] = writer.register_channel(ch.topic, ch.encoding, sid)
        self.errors = 0

    def write(self, kind: str, msg: object, log_ns: int) -> int:
        """Write what the decoded message ``msg`` (of codec kind ``kind``) makes; how many messages."""
        try:
            outputs = self.scene.feed(kind, msg)
        except Exception:  # a bug of the view: the log itself goes on
            self.errors += 1
            if self.errors == 1 or self.errors % 1000 == 0:
                log.exception("the view failed on a %s message (%d times so far)", kind, self.errors)
            return 0
        for o in outputs:
            seq = self._seq.get(o.topic, 0)
            self._seq[o.topic] = seq + 1
            self.writer.add_message(
                self._channels[o.topic], log_time=log_ns, data=o.data, publish_time=o.stamp_ns, sequence=seq
            )
        return len(outputs)
