"""Figures of a sweep's dataset (matplotlib, Agg): heatmaps over two axes, regions of attraction,
CDFs of Monte Carlo metrics. One panel per controller; PNGs written atomically."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..logs.files import commit, temp_path
from . import dataset

__all__ = ["PlotError", "plot_results", "heatmap", "region_of_attraction", "cdf", "line", "load", "Results",
           "LINE_METRICS",
           "CDF_METRICS", "ROA_KEYS", "OUTCOME_COLOURS"]

#: The metrics a CDF figure shows, with their axis labels.
CDF_METRICS: dict[str, str] = {
    "rms_x": "RMS(x - x_d), last 10 s [m]",
    "rms_theta": "RMS theta, last 10 s [deg]",
    "peak_theta": "peak |theta| [deg]",
    "peak_u": "peak |u| [N]",
    "iae_x": "IAE x [m s]",
    "settle_time": "settle time [s]",
}
#: Columns shown in degrees (stored in radians).
DEGREES = ("rms_theta", "peak_theta", "final_theta", "initial.theta")
#: The axes of a region of attraction.
ROA_KEYS = ("initial.theta", "initial.theta_dot")
#: Outcome of a run -> colour: settled (in the band for good), up but not settled, fell, and (a
#: sweep with a ``cart_bound``) settled after the cart went beyond the bound: no recovery.
OUTCOME_COLOURS = {"settled": "#4caf50", "up, not settled": "#ffc107", "fell": "#d32f2f",
                   "settled, cart beyond the bound": "#7b1fa2"}


class PlotError(ValueError):
    """Results that cannot be drawn as asked; the message says why and what would do."""


class Results:
    """A sweep's rows as numpy columns, with its axes (from ``_sweep.json``, else the columns)."""

    def __init__(self, root: Path):
        root = Path(root)
        if not root.is_dir():
            raise PlotError(f"{root}: no such sweep dataset (a folder OUT/NAME.parquet)")
        try:
            t = dataset.read_table(root)
        except Exception as e:  # an empty or foreign folder
            raise PlotError(f"{root}: cannot read the Parquet dataset: {e}") from None
        if t.num_rows == 0 or dataset.PARTITION not in t.column_names:
            raise PlotError(f"{root}: the dataset has no rows")
        self.root = root
        self.meta = dataset.read_meta(root)
        self.name = self.meta.get("name") or root.name.removesuffix(".parquet")
        self.cols = {k: np.asarray(v) for k, v in t.to_pydict().items()}
        known = set(dataset.METRICS) | {dataset.PARTITION}
        self.axes = list(self.meta.get("axes") or [c for c in t.column_names if c not in known])
        order = self.meta.get("controllers") or []
        present = list(dict.fromkeys(self.cols[dataset.PARTITION].tolist()))
        self.controllers = [c for c in order if c in present] + [c for c in present if c not in order]
        self.description = self.meta.get("sweep_file", {}).get("sweep", {}).get("description", "")

    def rows(self, controller: str) -> dict[str, np.ndarray]:
        sel = self.cols[dataset.PARTITION] == controller
        return {k: v[sel] for k, v in self.cols.items()}


def load(root: Path) -> Results:
    return Results(root)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        _pyplot().close(fig)
    return commit(tmp, path)


def _scale(key: str, v: np.ndarray) -> np.ndarray:
    return np.degrees(v) if key in DEGREES else v


def _label(key: str) -> str:
    units = {"plant.eta": "eta [kg/s]", "plant.M": "M [kg]", "plant.m": "m [kg]", "plant.l": "l [m]",
             "initial.theta": "theta0 [deg]", "initial.theta_dot": "theta_dot0 [rad/s]",
             "initial.x": "x0 [m]", "initial.x_dot": "x_dot0 [m/s]", "x_d": "x_d [m]", "duration": "duration [s]"}
    return units.get(key, key)


def _grid(res: Results, x: str, y: str, controller: str, reduce) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xs, ys, Z[y, x]) of ``reduce`` over the rows at each (x, y) (other axes pooled)."""
    r = res.rows(controller)
    xs, ys = np.unique(res.cols[x]), np.unique(res.cols[y])
    Z = np.full((len(ys), len(xs)), np.nan)
    xi, yi = np.searchsorted(xs, r[x]), np.searchsorted(ys, r[y])
    for j in range(len(ys)):
        for i in range(len(xs)):
            sel = (xi == i) & (yi == j)
            if np.any(sel):
                Z[j, i] = reduce(r, sel)
    return xs, ys, Z


def _ticks(ax, xs, ys, x: str, y: str) -> None:
    def fmt(v):
        return f"{v:.3g}"
    step_x = max(1, math.ceil(len(xs) / 9))
    step_y = max(1, math.ceil(len(ys) / 9))
    ax.set_xticks(range(0, len(xs), step_x), [fmt(v) for v in _scale(x, xs)[::step_x]], rotation=45)
    ax.set_yticks(range(0, len(ys), step_y), [fmt(v) for v in _scale(y, ys)[::step_y]])
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))


def _check_axes(res: Results, x: str | None, y: str | None, need: int = 2) -> tuple[str, str]:
    if len(res.axes) < need:
        raise PlotError(f"{res.root}: a heatmap needs two axes; this sweep has {res.axes} (try --kind cdf)")
    x = x or next(a for a in res.axes if a != y)  # --y alone: x is the first other axis
    y = y or next(a for a in res.axes if a != x)
    for k, opt in ((x, "--x"), (y, "--y")):
        if k not in res.axes:
            raise PlotError(f"{opt} {k!r} is not an axis of {res.root}; axes: {', '.join(res.axes)}")
    if x == y:
        raise PlotError(f"--x and --y are both {x!r}; give two different axes")
    return x, y


def heatmap(res: Results, x: str | None = None, y: str | None = None, out: Path | None = None) -> Path:
    """Falls (share of runs that fell) and median settle time over (x, y), one column per controller."""
    x, y = _check_axes(res, x, y)
    plt = _pyplot()
    n = len(res.controllers)
    fig, axs = plt.subplots(2, n, figsize=(3.6 * n + 1.2, 6.6), squeeze=False, constrained_layout=True)
    settle_max = 0.0
    grids = []
    for c in res.controllers:
        xs, ys, falls = _grid(res, x, y, c, lambda r, s: float(np.mean(r["fell"][s])))
        _, _, settle = _grid(res, x, y, c,
                             lambda r, s: float(np.nanmedian(r["settle_time"][s])) if np.any(np.isfinite(r["settle_time"][s])) else math.nan)
        grids.append((xs, ys, falls, settle))
        if np.any(np.isfinite(settle)):
            settle_max = max(settle_max, float(np.nanmax(settle)))
    for k, (c, (xs, ys, falls, settle)) in enumerate(zip(res.controllers, grids)):
        ax = axs[0, k]
        im0 = ax.imshow(falls, origin="lower", cmap="Reds", vmin=0, vmax=1, aspect="auto")
        ax.set_title(f"{c}: fell ({int(np.nansum(falls > 0))}/{falls.size} cells)")
        _ticks(ax, xs, ys, x, y)
        ax = axs[1, k]
        masked = np.ma.masked_invalid(settle)
        cmap = plt.get_cmap("viridis").with_extremes(bad="#bbbbbb")
        im1 = ax.imshow(masked, origin="lower", cmap=cmap, vmin=0, vmax=settle_max or 1, aspect="auto")
        ax.set_title(f"{c}: settle time (grey: never)")
        _ticks(ax, xs, ys, x, y)
    fig.colorbar(im0, ax=axs[0, :].tolist(), label="share of runs that fell")
    fig.colorbar(im1, ax=axs[1, :].tolist(), label="median settle time [s]")
    fig.suptitle(res.description or res.name)
    return _save(fig, (out or res.root.parent) / f"{res.name}-heatmap.png")


def outcome(r: dict[str, np.ndarray], allow_fall: bool = False, cart_bound: float | None = None) -> np.ndarray:
    """0 settled, 1 up but not settled, 2 fell, 3 settled with the cart beyond ``cart_bound``
    (OUTCOME_COLOURS order). With ``allow_fall`` (a swing-up sweep) a run that settles counts as
    settled whatever the pole did before, and one that does not is "fell" if it ever fell."""
    fell = r["fell"].astype(bool)
    settled = np.isfinite(r["settle_time"].astype(float))
    if not allow_fall:
        settled &= ~fell
    far = np.zeros_like(settled)
    if cart_bound is not None and "max_x_err" in r:
        far = settled & ~(r["max_x_err"].astype(float) <= cart_bound)
    return np.where(far, 3, np.where(settled, 0, np.where(fell, 2, 1)))


def judged_by(res: "Results") -> tuple[bool, float | None]:
    """(allow_fall, cart_bound) the sweep's ``set`` gives its scenarios (the base scenario's own
    otherwise unknown here: false, none)."""
    st = res.meta.get("sweep_file", {}).get("sweep", {}).get("set", {}) or {}
    bound = st.get("cart_bound")
    return bool(st.get("allow_fall", False)), (float(bound) if isinstance(bound, (int, float)) else None)


def region_of_attraction(res: Results, x: str | None = None, y: str | None = None, out: Path | None = None) -> Path:
    """Outcome (settled / up, not settled / fell) over (theta0, theta_dot0), one panel per
    controller, and a last panel with each controller's settled region outlined."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    x, y = _check_axes(res, x or ROA_KEYS[0], y or ROA_KEYS[1])
    allow_fall, bound = judged_by(res)
    plt = _pyplot()
    n = len(res.controllers)
    fig, axs = plt.subplots(1, n + 1, figsize=(3.6 * (n + 1), 3.9), squeeze=False, constrained_layout=True)
    cmap = ListedColormap(list(OUTCOME_COLOURS.values()))
    line_colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    xs = ys = None
    over = axs[0, n]
    handles = []
    for k, c in enumerate(res.controllers):
        xs, ys, Z = _grid(res, x, y, c, lambda r, s: float(np.max(outcome(
            {k_: v[s] for k_, v in r.items()}, allow_fall, bound))))
        ax = axs[0, k]
        ax.imshow(Z, origin="lower", cmap=cmap, vmin=-0.5, vmax=len(OUTCOME_COLOURS) - 0.5, aspect="auto",
                  interpolation="nearest")
        ok = int(np.sum(Z == 0))
        title = f"{c}: settled {ok}/{Z.size}"
        if bound is not None and "max_x_err" in res.cols:
            r = res.rows(c)
            title += f"\nmax |x - x_d| {np.nanmax(r['max_x_err'].astype(float)):.2f} m"
        ax.set_title(title, fontsize=10)
        _ticks(ax, xs, ys, x, y)
        col = line_colours[k % len(line_colours)]
        if np.any(Z == 0):  # padded, so that a region touching the edge is closed
            over.contour(np.arange(-1, len(xs) + 1), np.arange(-1, len(ys) + 1),
                         np.pad((Z == 0).astype(float), 1), levels=[0.5], colors=[col], linewidths=2)
        handles.append(Patch(facecolor="none", edgecolor=col, linewidth=2, label=c))
    over.set_xlim(-0.5, len(xs) - 0.5)
    over.set_ylim(-0.5, len(ys) - 0.5)
    _ticks(over, xs, ys, x, y)
    over.set_title("settled region, outlined")
    over.legend(handles=handles, loc="upper right", fontsize=8)
    shown = {k: v for i, (k, v) in enumerate(OUTCOME_COLOURS.items()) if i < 3 or bound is not None}
    fig.legend(handles=[Patch(color=v, label=k) for k, v in shown.items()], loc="lower center",
               ncol=len(shown), bbox_to_anchor=(0.5, -0.08))
    fig.suptitle(res.description or res.name)
    return _save(fig, (out or res.root.parent) / f"{res.name}-roa.png")


def cdf(res: Results, out: Path | None = None, metrics: Sequence[str] = tuple(CDF_METRICS)) -> Path:
    """Empirical CDFs of the metrics over the runs that did not fall, one line per controller."""
    plt = _pyplot()
    cols = 3
    rows = math.ceil(len(metrics) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False, constrained_layout=True)
    for i, m in enumerate(metrics):
        ax = axs[i // cols, i % cols]
        for c in res.controllers:
            r = res.rows(c)
            up = ~r["fell"].astype(bool)
            v = _scale(m, r[m][up].astype(float))
            v = np.sort(v[np.isfinite(v)])
            n = len(r["fell"])
            label = f"{c} ({int(np.sum(~up))}/{n} fell)"
            if len(v):
                ax.step(v, np.arange(1, len(v) + 1) / n, where="post", label=label)
            else:  # every run fell: no curve, but the legend says so
                ax.plot([], [], label=label)
        ax.set_xlabel(CDF_METRICS.get(m, m))
        ax.set_ylabel("share of runs")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
    for j in range(len(metrics), rows * cols):
        axs[j // cols, j % cols].set_visible(False)
    fig.suptitle((res.description or res.name) + " (runs that did not fall; a fall caps the curve below 1)")
    return _save(fig, (out or res.root.parent) / f"{res.name}-cdf.png")


#: The metrics a line figure shows against one axis, with their axis labels.
LINE_METRICS: dict[str, str] = {
    "settle_time": "settle time [s]",
    "peak_theta": "peak |theta| [deg]",
    "step_time_median": "controller step, median [us]",
}


def line(res: Results, x: str | None = None, out: Path | None = None,
         metrics: Sequence[str] = tuple(LINE_METRICS)) -> Path:
    """Metrics against one axis (a tuning question: what a setting buys and costs), one line per
    controller; a point whose run fell is marked with a cross at the bottom of the panel."""
    plt = _pyplot()
    key = x or res.axes[0]
    if key not in res.cols:
        raise PlotError(f"{key!r} is not an axis of {res.name}; axes: {', '.join(res.axes)}")
    fig, axs = plt.subplots(1, len(metrics), figsize=(4.4 * len(metrics), 3.4), squeeze=False,
                            constrained_layout=True)
    for ax, m in zip(axs[0], metrics):
        for c in res.controllers:
            r = res.rows(c)
            order = np.argsort(r[key].astype(float))
            xs = _scale(key, r[key].astype(float)[order])
            v = _scale(m, r[m].astype(float)[order]) * (1e6 if m == "step_time_median" else 1.0)
            up = ~r["fell"].astype(bool)[order]
            (ln,) = ax.plot(xs[up], v[up], "o-", label=c)
            if np.any(~up):
                ax.plot(xs[~up], np.zeros(int(np.sum(~up))), "x", color=ln.get_color(), label=f"{c}: fell")
        ax.set_xlabel(key)
        ax.set_ylabel(LINE_METRICS.get(m, m))
        ax.grid(alpha=0.3)
    axs[0][0].legend(fontsize=8)
    fig.suptitle(res.description or res.name)
    return _save(fig, (out or res.root.parent) / f"{res.name}-line.png")


def plot_results(root: Path, kind: str = "auto", x: str | None = None, y: str | None = None,
                 out: Path | None = None) -> list[Path]:
    """The figures of a sweep; ``auto``: a region of attraction for (initial.theta,
    initial.theta_dot), a heatmap for two or more axes, a CDF for a seed axis, lines for one
    other axis."""
    res = load(root)
    if kind == "auto":
        if set(ROA_KEYS) <= set(res.axes) and x is None and y is None:
            kind = "roa"
        else:
            kind = "heatmap" if len(res.axes) >= 2 else ("cdf" if res.axes[0] == "seed" else "line")
    if kind == "roa":
        return [region_of_attraction(res, x, y, out)]
    if kind == "heatmap":
        return [heatmap(res, x, y, out)]
    if kind == "cdf":
        return [cdf(res, out)]
    if kind == "line":
        return [line(res, x, out)]
    raise PlotError(f"unknown kind {kind!r}; valid: auto, heatmap, roa, cdf, line")
