"""MCAP log files: reading them (:mod:`.read`), naming new ones without overwriting an old one
(:mod:`.paths`) and recovering one cut short by a crash (:mod:`.recover`).  The recording process
that writes them is :mod:`pug_agent.logger`."""
