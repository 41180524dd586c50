"""The project's tools: benchmarks, measuring and tuning runs, document generators. A package,
run from the checkout's root as ``python -m tools.NAME`` (see docs/testing.md and each module's
docstring); ``tools.machine`` is the one description of the machine their figures ran on.

- ``tools.bench``: the controller and end-to-end benchmark (docs/bench.md);
- ``tools.bench_logs``, ``tools.bench_sweep``, ``tools.tracking_bench``: the log writers', the
  sweep's and the planned move's costs;
- ``tools.baselines``, ``tools.compare``, ``tools.tune``, ``tools.estimation``: the studies behind
  docs/comparison.md, docs/tuning.md and docs/estimation.md;
- ``tools.results``: the README's and the docs' generated blocks (``--check`` in the tests);
- ``tools.signal_matrix``: the commands under every stop signal;
- ``tools.mutation``: mutation testing of the core (docs/testing.md).
"""
