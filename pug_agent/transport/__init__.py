"""Transport: Zenoh sessions (:mod:`.session`), key expressions (:mod:`.topics`), wire messages
(:mod:`.codec`) and reject counting (:mod:`.counters`).  ``docs/topics.md`` is the contract."""
