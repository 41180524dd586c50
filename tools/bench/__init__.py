"""The gsmpc benchmark (``python -m tools.bench``, from the repository root): controller step
latency, the same MPC solved by other means, closed-loop throughput and log cost per row, the
main command and the whole paper end to end, and the cost's scaling with the horizon and the bank.

A benchmark, not a timed unit test: it measures, prints the machine, the load and a table,
writes the figures as JSON, and prints the goals PASS/MISS (they never fail the run). It uses
gsmpc's public API only.

Modules: ``common`` (timing, statistics, the stage log), ``tools.machine`` (what it ran on),
``latency`` (the recorded closed loops), ``methods`` (the same QP by other means, replayed),
``throughput`` (one case: physics floor, logs off/on, log cost per row), ``endtoend`` (the main
command and the whole paper as subprocesses against the same physics run alone), ``physics``
(the physics-alone subprocess), ``scaling`` (cost per step against p and the bank size),
``baseline`` (the same figures by an older checkout's bench, in the same run), ``report``
(goals and the text report), ``__main__`` (the command line).
"""
