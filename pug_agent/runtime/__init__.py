"""The live agent: timed loops, the cascade of levels on them, the daemon and ``pug run``."""
