"""The paper's figure layout (Figs. 9-16): x, x_dot, theta, theta_dot and u against time, cases overlaid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import atomic_write

__all__ = ["plot_scenario", "FigureSink"]

CASE_STYLE = {"A": ("tab:blue", "-"), "B": ("tab:orange", "--"), "C": ("tab:green", "-."), "D": ("tab:red", ":")}
PANELS = (
    ("x", "x [m]", 1.0),
    ("x_dot", "ẋ [m/s]", 1.0),
    ("theta", "θ [deg]", 180.0 / np.pi),
    ("theta_dot", "θ̇ [deg/s]", 180.0 / np.pi),
    ("u", "u [N]", 1.0),
)


def plot_scenario(traces: dict[str, dict], title: str, path: Path, x_d: float | None = None) -> Path:
    """Write a five-panel figure of the cases in ``traces`` (case -> trace arrays) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 11), sharex=True, constrained_layout=True)
    for case, tr in traces.items():
        color, ls = CASE_STYLE.get(case, ("k", "-"))
        for ax, (key, _, scale) in zip(axes, PANELS):
            ax.plot(tr["t"], np.asarray(tr[key]) * scale, color=color, ls=ls, lw=1.2, label=f"case {case}")
    for ax, (key, label, _) in zip(axes, PANELS):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    if x_d is not None:
        axes[0].axhline(x_d, color="k", lw=0.8, alpha=0.5, label=f"x_d = {x_d:g} m")
    axes[0].legend(loc="lower right", ncol=5, fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    path = Path(path)
    try:
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path


class FigureSink:
    """The scenario's figure, ``<out_dir>/<scenario>.png``."""

    @classmethod
    def for_run(cls, ctx) -> "FigureSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)

    def write(self, run) -> list[Path]:
        sc = run.scenario
        title = f"{sc.name} — {run.controller_name} on {run.plant}\n{sc.description}"
        path = self.out_dir / f"{sc.name}.png"
        return [plot_scenario({r.case: r.trace for r in run.results}, title, path, sc.x_d)]
