"""What the sweep tests share: the text of a small sweep file (``sweep_file``, and ``SMALL``, the
2 x 3 sweep most of them run), and ``BASE``, a scenario file of one scenario for the sweeps that
run on a scenario file of their own.

The text keeps one layout (one key a line, ``set = { duration = D }``, each axis a table) so that
a test may ``.replace`` a line of it."""

import json

#: A scenario file of one scenario, "base", for a sweep with ``scenario_file = "base.toml"``.
BASE = """
[[scenario]]
name = "base"
x_d = 1.0
"""

#: Two axes of the small sweeps: the friction eta, and the initial angle over ±0.3 rad.
ETA = ("plant.eta", "values = [5.0, 10.0]")
THETA = ("initial.theta", "grid = { start = -0.3, stop = 0.3, num = 3 }")


def sweep_file(name: str, axes, *, scenario: str = "pulse_xd1", scenario_file: str | None = None,
               case: str = "A", controllers=("gsmpc", "single"), duration: float = 2.0) -> str:
    """A sweep file's text: ``axes`` is a sequence of (key, the axis's values line)."""
    lines = ["", "[sweep]", f"name = {json.dumps(name)}", f"scenario = {json.dumps(scenario)}"]
    if scenario_file is not None:
        lines.append(f"scenario_file = {json.dumps(scenario_file)}")
    lines += [f"case = {json.dumps(case)}", f"controllers = {json.dumps(list(controllers))}",
              f"set = {{ duration = {duration!r} }}"]
    for key, values in axes:
        lines += ["", "[[sweep.axis]]", f"key = {json.dumps(key)}", values]
    return "\n".join(lines) + "\n"


# 2 s runs: short, but long enough for a tilted start to either settle or fall.
SMALL = sweep_file("small", [ETA, THETA])
SMALL_ROWS = 2 * 2 * 3


def seed_sweep(num: int) -> str:
    """A sweep "ds" of 0.5 s runs on BASE (scenario_file base.toml), seeds 0 .. num - 1, both
    controllers."""
    return sweep_file("ds", [("seed", f"grid = {{ start = 0, stop = {num - 1}, num = {num} }}")], scenario="base",
                      scenario_file="base.toml", duration=0.5)
