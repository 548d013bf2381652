"""The experiments behind ``results/``: one module per experiment, each

* a ``Config`` dataclass (what to measure; invalid settings raise ``ValueError`` naming the
  field),
* ``run(config) -> dict``: the measurements, JSON-ready except top-level keys starting with
  ``_`` (arrays and models kept in memory for the figures, never written: see
  ``_bench.write_json``),
* ``plot(result, out) -> list[Path]``: the figures (and tables) of a ``run`` result, written
  only under ``out``.

The command lines in ``scripts/`` are thin entry points: parse the options into a
``Config``, ``run``, write ``--json``, ``plot`` into ``--out``. Their options and JSON keys are
what ``reproduce.py``, the tests and the README call. The package lives beside the scripts,
not in the library: experiments use the bench and test extras (matplotlib, dtaidistance,
movement_primitives) and read the library, never the other way round.

``steps`` holds the main job's step list, read by ``reproduce.py``.
"""
