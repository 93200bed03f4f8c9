"""The fault-injection suite: kills, corruption, bad input, concurrency and security cases run
against the real CLI on a tiny synthetic world; ``python -m reliability`` writes the results as a
Markdown table (``docs/RELIABILITY.md``).

Modules: ``world`` (the tiny world and a CLI runner), ``watch`` (the cache invariant and a poller),
``compare`` (entry outputs, timing-normalised for train), ``readers`` (the library readers under
test and how they reacted), one module per case family (``kill``, ``corrupt``, ``flips``,
``badinput``, ``limits``, ``concurrency``, ``security``), ``scan`` (unsafe-load source scan),
``record`` (a result row), ``table`` (the Markdown writer) and ``suite`` (selects and runs the cases).
"""
