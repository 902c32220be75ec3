"""The live view in Foxglove: a robot's world and the agent's mind as Foxglove's messages.

:mod:`pug_agent.view.scene` turns pug messages into Foxglove's schemas (one conversion, used both by
``pug view``, which serves them on Foxglove's WebSocket protocol, :mod:`pug_agent.view.node`, and by
``pug log``, which records them beside the pug channels, :mod:`pug_agent.view.recording`);
:mod:`pug_agent.view.layout` builds the Foxglove layout that shows them (``docs/foxglove-layout.json``).
Like ``pug plot`` this is a view of one kind of domain: the two-dimensional world of ``pug sim``.
"""
