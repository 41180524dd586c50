"""The physics alone, as its own process: ``python -m tools.bench.physics JOB.pickle``.

JOB holds, per case, X0, the held inputs and the disturbance runs per control period (what the
closed loop hands to ``Plant.hold``). The process imports what the physics needs (numpy, MuJoCo,
the plant), builds the plant and replays every case; it prints, as JSON, the seconds it spent
reading the job (the caller subtracts them: the floor counts start-up and physics only).
"""

from __future__ import annotations

import json
import pickle
import sys
import time

__all__ = ["main"]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    t0 = time.perf_counter()
    with open(argv[0], "rb") as fh:
        cases = pickle.load(fh)
    load_s = time.perf_counter() - t0
    import numpy as np

    from gsmpc.plant import make_plant

    plant = make_plant("mujoco")
    t1 = time.perf_counter()
    for X0, u, runs in cases:
        plant.reset(np.asarray(X0, dtype=float))
        hold = plant.hold
        for k in range(len(u)):
            hold(u[k], runs[k])
    print(json.dumps({"load_s": load_s, "physics_s": time.perf_counter() - t1}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
