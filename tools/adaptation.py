"""What the robust controller's estimate of M and eta does over a run, against the true plant: the
figure docs/img/adaptation.png and the numbers of docs/robustness.md ("The robust controller").

Usage (from the repository root)::

    python -m tools.adaptation            # run and draw (a minute or two)
    python -m tools.adaptation --render   # the figure from docs/adaptation_results.json

Case D of pulse_xd20 (the 20 m move, the pole pulse at 8 s and the cart pulse at 15 s) with the
``robust`` controller on MuJoCo, through the public API, on three plants of the eta x M map (the
controller keeps Table 1): M x 1.68 with eta x 0.71, M x 0.59 with eta x 1.68, and M x 1.19; each
with the exact state and with encoders (the EKF, the controller's own filter). The trace's
``M_hat``, ``eta_hat`` and ``d_hat`` are drawn against the plant's M, eta and f_m + f_M.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import gsmpc
from gsmpc.model.params import PARAMS
from gsmpc.study.scenarios import get_scenario

from .machine import describe

DOCS = Path("docs")
RESULTS = DOCS / "adaptation_results.json"
FIGURE = DOCS / "img" / "adaptation.png"
#: (label, M factor, eta factor) of the plants run: two corners of the map and the issue's 1.19.
PLANTS = (("M x 1.68, eta x 0.71", 1.681792830507429, 0.7071067811865476),
          ("M x 0.59, eta x 1.68", 0.5946035575013605, 1.681792830507429),
          ("M x 1.19", 1.189207115002721, 1.0))
SENSORS = ("exact", "encoders")
SPAN = 20.0  # [s] kept and drawn: both pulses


def kept(t: np.ndarray) -> np.ndarray:
    """The samples kept in the JSON: every one of the first second (the estimate converges in
    0.1 s), then every fifth, up to SPAN."""
    k = np.arange(len(t))
    return (t <= SPAN + 1e-9) & ((t <= 1.0 + 1e-9) | (k % 5 == 0))


def run() -> dict:
    out = {"machine": describe(), "runs": {}}
    base = get_scenario("pulse_xd20")
    for label, fM, fe in PLANTS:
        for sensor in SENSORS:
            sc = replace(base, plant=(("M", PARAMS.M * fM), ("eta", PARAMS.eta * fe)))
            if sensor == "encoders":
                sc = replace(sc, sensor=replace(sc.sensor, measure=("x", "theta")))
            with tempfile.TemporaryDirectory() as tmp:
                opts = gsmpc.RunOptions(out=Path(tmp), sinks=(), cases=("D",),
                                        config=gsmpc.ControllerConfig(kind="robust"), jobs=1)
                res = gsmpc.run_study([sc], opts).results[0]
            tr = res.trace
            keep = {k: np.asarray(tr[k], dtype=float)[kept(np.asarray(tr["t"]))].round(5).tolist()
                    for k in ("t", "M_hat", "eta_hat", "d_hat", "f_m", "f_M", "theta")}
            t = np.asarray(tr["t"])
            err = {}
            for at in (0.06, 0.5, 2.0, 20.0):
                k = int(np.searchsorted(t, at))
                err[f"{at:g}"] = (float(tr["M_hat"][k] / sc.plant_params.M - 1), float(tr["eta_hat"][k] / sc.plant_params.eta - 1))
            out["runs"][f"{label} | {sensor}"] = {"M": sc.plant_params.M, "eta": sc.plant_params.eta,
                                                  "passed": res.passed, "failures": res.failures,
                                                  "settle_time": res.metrics.get("settle_time"),
                                                  "relative_error_at": err, "events": res.events[:6], "trace": keep}
            print(f"{label:24s} {sensor:8s} passed={res.passed} settle={res.metrics.get('settle_time')} "
                  + " ".join(f"t={k}s: M {100 * m:+.1f}% eta {100 * e:+.1f}%" for k, (m, e) in err.items()), flush=True)
    return out


def render(data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    for i, (key, r) in enumerate(data["runs"].items()):
        tr = r["trace"]
        t = np.array(tr["t"])
        style = "-" if key.endswith("exact") else "--"
        c = f"C{i // 2}"
        axs[0].plot(t, np.array(tr["M_hat"]) / r["M"], style, color=c, label=key)
        axs[1].plot(t, np.array(tr["eta_hat"]) / r["eta"], style, color=c)
        if i == 0:
            axs[2].plot(t, np.array(tr["f_m"]) + np.array(tr["f_M"]), color="k", lw=2, label="f_m + f_M (true)")
        axs[2].plot(t, tr["d_hat"], style, color=c, lw=1)
    axs[0].set_ylabel("M_hat / M")
    axs[1].set_ylabel("eta_hat / eta")
    axs[2].set_ylabel("d_hat [N]")
    axs[2].set_xlabel("t [s]")
    for ax in axs[:2]:
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylim(0.4, 1.8)
    axs[0].legend(fontsize=8, ncol=2)
    axs[2].legend(fontsize=8)
    axs[0].set_title("robust on pulse_xd20 case D: the estimate against the plant (solid: exact state; dashed: encoders + EKF)",
                     fontsize=10)
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    print(f"wrote {FIGURE}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.adaptation", description=__doc__.splitlines()[0])
    ap.add_argument("--render", action="store_true", help="only draw the figure from the JSON")
    a = ap.parse_args(argv)
    if a.render:
        data = json.loads(RESULTS.read_text())
    else:
        data = run()
        RESULTS.write_text(json.dumps(data, indent=1))
    print(data["machine"])
    render(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
