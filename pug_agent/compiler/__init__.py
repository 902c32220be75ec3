"""The compiler: knowledge lowered once to one IR, run by a backend.

- :mod:`~pug_agent.compiler.builtins`: the one table of functions (arity, types, scalar and
  vector meaning, code, failures, NaN rule);
- :mod:`~pug_agent.compiler.ir`: typed rules and expressions;
- :mod:`~pug_agent.compiler.lower`: elements to IR, with every check of meaning;
- :mod:`~pug_agent.compiler.reference`: what a program means, plainly (the tests' oracle);
- the backends, which compute the same: generated Python for one cycle at a time, numpy over
  arrays for large scenes and batches of rollouts.
"""
