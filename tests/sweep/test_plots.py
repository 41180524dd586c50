"""The figures of a sweep's dataset (sweep/plots.py), on datasets written here with known rows (no
cluster): what each figure shows (its cells, curves, titles, labels and ticks, read from the
figure as it is saved), which figure ``auto`` draws, and each refusal by its message."""

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("matplotlib")

from matplotlib.colors import to_rgba  # noqa: E402

from gsmpc.sweep import dataset, plots  # noqa: E402
from gsmpc.sweep.plots import PlotError, Results, plot_results  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def row(**over):
    r = {"fell": False, "settle_time": 1.0, "peak_theta": 0.1, "peak_u": 2.0, "iae_x": 0.3, "final_x_err": 0.01,
         "final_theta": 0.02, "rms_x": 0.03, "rms_theta": 0.04, "wall_time": 0.5, "passed": True, "sim_time": 2.0,
         "diverged": math.nan, "step_time_median": 1e-4, "estimator": "none", "max_x_err": 0.05}
    r.update(over)
    return r


def make(tmp_path, name, axes, rows_by_controller, meta=True, description=""):
    """A dataset OUT/NAME.parquet of these rows; its _sweep.json as the engine writes its fields
    (axes, controllers, name, the sweep file's description), unless ``meta`` is False."""
    root = dataset.dataset_path(tmp_path / "out", name)
    for c, rows in rows_by_controller.items():
        dataset.write_part(root, c, rows, axes)
    if meta:
        dataset.write_meta(root, {"name": name, "axes": axes, "controllers": list(rows_by_controller),
                                  "sweep_file": {"sweep": {"description": description}}})
    return root


@pytest.fixture
def drawn(monkeypatch):
    """Each figure as it is saved: its size, its panels (title, labels, ticks, images, lines,
    legend), its legends and title. Not rendered (a PNG costs a second here): the tests that
    check the PNG files use ``saved``."""
    return spy_on_save(monkeypatch, render=False)


@pytest.fixture
def saved(monkeypatch):
    """As ``drawn``, and the real _save writes each PNG."""
    return spy_on_save(monkeypatch, render=True)


def handle_style(h):
    """A legend entry's look: a patch's face, edge and width, or a line's colour and marker."""
    if hasattr(h, "get_facecolor"):
        return tuple(h.get_facecolor()), tuple(h.get_edgecolor()), h.get_linewidth()
    return h.get_color(), h.get_marker()


def spy_on_save(monkeypatch, render):
    figures = []
    real = plots._save

    def spy(fig, path):
        fig.draw_without_rendering()  # the layout, as savefig would make it
        panels = []
        for ax in fig.axes:
            legend = ax.get_legend()
            bar = getattr(ax, "_colorbar", None)
            panels.append({
                "title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
                "xticks": [t.get_text() for t in ax.get_xticklabels()],
                "yticks": [t.get_text() for t in ax.get_yticklabels()],
                "xrotation": {t.get_rotation() for t in ax.get_xticklabels()},
                "images": [(np.ma.filled(np.ma.asarray(im.get_array(), dtype=float), np.nan), im.get_clim())
                           for im in ax.images],
                "image_style": [{"origin": im.origin, "interpolation": im.get_interpolation(),
                                 "cmap": im.get_cmap().name, "colors": getattr(im.get_cmap(), "colors", None),
                                 "bad": tuple(im.get_cmap().get_bad())} for im in ax.images],
                "aspect": ax.get_aspect(),
                "lines": [(ln.get_label(), np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float))
                          for ln in ax.get_lines()],
                "line_style": [(ln.get_marker(), ln.get_linestyle(), ln.get_drawstyle(), ln.get_color())
                               for ln in ax.get_lines()],
                "legend": [t.get_text() for t in legend.get_texts()] if legend else None,
                "legend_style": (legend._loc, legend.get_texts()[0].get_fontsize(),
                                 [handle_style(h) for h in legend.legend_handles]) if legend else None,
                "visible": ax.get_visible(), "collections": len(ax.collections), "ylim": ax.get_ylim(),
                "xlim": ax.get_xlim(),
                "contours": [(list(c.levels), [tuple(e) for e in c.get_edgecolor()], list(c.get_linewidth()),
                              [tuple(np.round(pth.get_extents().bounds, 6)) for pth in c.get_paths() if len(pth.vertices)])
                             for c in ax.collections if hasattr(c, "levels")],
                "grid": [(gl.get_visible(), gl.get_alpha()) for gl in ax.get_xgridlines()][:1],
                "box": tuple(np.round(ax.get_position().bounds, 4)),
                "colorbar": (bar.ax.get_ylabel(), bar.mappable.axes.get_title()) if bar is not None else None,
            })
        figures.append({"size": tuple(fig.get_size_inches()), "panels": panels, "path": Path(path),
                        "suptitle": fig._suptitle.get_text() if fig._suptitle else None,
                        "layout": type(fig.get_layout_engine()).__name__,
                        "legends": [[t.get_text() for t in lg.get_texts()] for lg in fig.legends],
                        "legend_style": [(lg._loc, lg._ncols, tuple(np.round(lg.get_bbox_to_anchor().transformed(
                            fig.transFigure.inverted()).bounds[:2], 4)), [tuple(h.get_facecolor()) for h in
                                                                            lg.legend_handles]) for lg in fig.legends]})
        if render:
            return real(fig, path)
        plots._pyplot().close(fig)
        return Path(path)

    monkeypatch.setattr(plots, "_save", spy)
    return figures


# -- a region of attraction -----------------------------------------------------------------------

THETA = (-0.2, 0.0, 0.2)
THETA_DOT = (-1.0, 1.0)


def roa_rows(outcomes):
    """Rows over THETA x THETA_DOT; outcomes[(i, j)]: 's' settled, 'u' up, not settled, 'f' fell."""
    out = []
    for i, th in enumerate(THETA):
        for j, thd in enumerate(THETA_DOT):
            o = outcomes.get((i, j), "s")
            out.append(row(**{"initial.theta": th, "initial.theta_dot": thd, "fell": o == "f",
                              "settle_time": 1.0 if o == "s" else math.nan}))
    return out


ROA_AXES = {"initial.theta": "float64", "initial.theta_dot": "float64"}


@pytest.fixture
def roa(tmp_path):
    return make(tmp_path, "roa", ROA_AXES, {"gsmpc": roa_rows({(0, 0): "f", (2, 1): "u"}),
                                            "single": roa_rows({(0, 0): "f", (0, 1): "f", (1, 0): "f"})},
                description="regions")


def test_a_region_of_attraction_shows_each_runs_outcome(roa, saved):
    assert plot_results(roa) == [roa.parent / "roa-roa.png"]
    assert (roa.parent / "roa-roa.png").read_bytes()[:8] == PNG
    (fig,) = saved
    assert fig["size"] == pytest.approx((3.6 * 3, 3.9)) and fig["suptitle"] == "regions"
    g, s, over = fig["panels"]
    assert g["title"] == "gsmpc: settled 4/6" and s["title"] == "single: settled 3/6"
    (z, clim), = g["images"]
    # Z[theta_dot, theta]: 0 settled, 1 up, 2 fell (3, settled with the cart beyond a bound: none here)
    assert z.tolist() == [[2.0, 0.0, 0.0], [0.0, 0.0, 1.0]] and clim == (-0.5, 3.5)
    assert s["images"][0][0].tolist() == [[2.0, 2.0, 0.0], [2.0, 0.0, 0.0]]
    assert g["xlabel"] == "theta0 [deg]" and g["ylabel"] == "theta_dot0 [rad/s]"
    assert g["xticks"] == ["-11.5", "0", "11.5"] and g["yticks"] == ["-1", "1"]  # theta in degrees
    assert over["title"] == "settled region, outlined" and over["legend"] == ["gsmpc", "single"]
    assert over["collections"] >= 2 and over["images"] == []  # one outline per controller
    assert over["xticks"] == g["xticks"] and (over["xlabel"], over["ylabel"], over["yticks"]) == (
        g["xlabel"], g["ylabel"], g["yticks"])
    assert fig["legends"] == [["settled", "up, not settled", "fell"]]  # a sweep without a cart bound
    assert list(plots.OUTCOME_COLOURS) == ["settled", "up, not settled", "fell", "settled, cart beyond the bound"]
    # how it is drawn: the outcome colours cell by cell, each controller's settled region outlined
    assert fig["layout"] == "ConstrainedLayoutEngine"
    for panel in (g, s):
        (style,) = panel["image_style"]
        assert (style["origin"], style["interpolation"], style["colors"]) == (
            "lower", "nearest", list(plots.OUTCOME_COLOURS.values()))
        assert panel["aspect"] == "auto" and panel["xrotation"] == {45.0}
    assert (over["xlim"], over["ylim"]) == ((-0.5, 2.5), (-0.5, 1.5))  # the cells' edges
    c0, c1 = to_rgba("C0"), to_rgba("C1")
    assert over["contours"] == [([0.5], [c0], [2], [(-0.5, -0.5, 3.0, 2.0)]),  # gsmpc's 4 cells
                                ([0.5], [c1], [2], [(0.5, -0.5, 2.0, 2.0)])]  # single's 3
    assert over["legend_style"] == (1, 8.0, [((0.0, 0.0, 0.0, 0.0), c0, 2.0), ((0.0, 0.0, 0.0, 0.0), c1, 2.0)])
    assert fig["legend_style"] == [(8, 3, (0.5, -0.08), [to_rgba(v) for v in list(plots.OUTCOME_COLOURS.values())[:3]])]


def test_a_swing_up_regions_outcomes_are_judged_by_its_sweeps_set(tmp_path, drawn):
    """A sweep whose set allows falls and bounds the cart: a run that fell and then settled is
    settled, one that settled with the cart beyond the bound is its own outcome, and each panel
    says how far the cart went."""
    rows = roa_rows({(0, 0): "f", (2, 1): "u"})
    rows[0]["settle_time"] = 1.0  # fell, then settled: a swing-up
    rows[2]["max_x_err"] = 2.5  # (1, 0): settled 2.5 m from the target, beyond the bound
    root = make(tmp_path, "swing", ROA_AXES, {"gsmpc": rows})
    dataset.write_meta(root, {"name": "swing", "axes": ROA_AXES, "controllers": ["gsmpc"],
                              "sweep_file": {"sweep": {"set": {"allow_fall": True, "cart_bound": 1.0}}}})
    plots.region_of_attraction(Results(root))
    (fig,) = drawn
    g = fig["panels"][0]
    (z, _), = g["images"]
    assert z.tolist() == [[0.0, 3.0, 0.0], [0.0, 0.0, 1.0]]  # Z[theta_dot, theta]
    assert g["title"] == "gsmpc: settled 4/6\nmax |x - x_d| 2.50 m"
    assert fig["legends"] == [list(plots.OUTCOME_COLOURS)]  # the fourth outcome shown
    unbounded = make(tmp_path / "u", "swing", ROA_AXES, {"gsmpc": rows})
    plots.region_of_attraction(Results(unbounded))
    assert drawn[1]["panels"][0]["images"][0][0].tolist() == [[2.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # judged as a study
    assert drawn[1]["panels"][0]["title"] == "gsmpc: settled 4/6"


def test_a_controller_that_never_settles_has_no_outline(tmp_path, drawn):
    root = make(tmp_path, "r", ROA_AXES, {"gsmpc": roa_rows({}), "lqr": roa_rows({k: "f" for k in
                                                                               [(i, j) for i in range(3)
                                                                                for j in range(2)]})})
    plots.region_of_attraction(Results(root))
    (fig,) = drawn
    assert fig["panels"][1]["title"] == "lqr: settled 0/6"
    assert fig["panels"][2]["collections"] == 1 and fig["panels"][2]["legend"] == ["gsmpc", "lqr"]
    # the one outline is gsmpc's, around the whole grid (it settled everywhere)
    assert fig["panels"][2]["contours"] == [([0.5], [to_rgba("C0")], [2], [(-0.5, -0.5, 3.0, 2.0)])]
    assert fig["suptitle"] == "r"  # no description: the name


def test_the_outcome_of_a_run():
    r = {"fell": np.array([False, False, True, True]), "settle_time": np.array([1.0, math.nan, 1.0, math.nan])}
    assert plots.outcome(r).tolist() == [0, 1, 2, 2]


def test_a_swing_up_that_settles_after_a_fall_is_settled_and_a_far_cart_is_its_own_outcome():
    r = {"fell": np.array([False, False, True, True, False, False]),
         "settle_time": np.array([1.0, math.nan, 1.0, math.nan, 2.0, 2.0]),
         "max_x_err": np.array([0.5, 0.5, 4.0, 0.5, math.nan, 3.0])}
    assert plots.outcome(r).tolist() == [0, 1, 2, 2, 0, 0]  # no bound: the cart's excursion is not judged
    assert plots.outcome(r, allow_fall=True).tolist() == [0, 1, 0, 2, 0, 0]  # fell, then settled: settled
    # beyond the bound (or not known: NaN) a settled run is 3; exactly at it, still settled
    assert plots.outcome(r, cart_bound=3.0).tolist() == [0, 1, 2, 2, 3, 0]
    assert plots.outcome(r, allow_fall=True, cart_bound=3.0).tolist() == [0, 1, 3, 2, 3, 0]
    bare = {k: r[k] for k in ("fell", "settle_time")}  # a dataset without the column: no far runs
    assert plots.outcome(bare, cart_bound=3.0).tolist() == [0, 1, 2, 2, 0, 0]
    assert plots.outcome(r, cart_bound=3.0).dtype.kind == "i"


class _Meta:
    def __init__(self, meta):
        self.meta = meta


@pytest.mark.parametrize("meta, judged", [
    ({}, (False, None)),
    ({"sweep_file": {"sweep": {}}}, (False, None)),
    ({"sweep_file": {"sweep": {"set": None}}}, (False, None)),
    ({"sweep_file": {"sweep": {"set": {"allow_fall": True}}}}, (True, None)),
    ({"sweep_file": {"sweep": {"set": {"cart_bound": 3}}}}, (False, 3.0)),
    ({"sweep_file": {"sweep": {"set": {"allow_fall": 1, "cart_bound": 2.5, "duration": 4.0}}}}, (True, 2.5)),
    ({"sweep_file": {"sweep": {"set": {"cart_bound": "far"}}}}, (False, None)),
])
def test_a_sweep_is_judged_by_what_its_set_gives_its_scenarios(meta, judged):
    got = plots.judged_by(_Meta(meta))
    assert got == judged and type(got[0]) is bool and (got[1] is None or type(got[1]) is float)


# -- a heatmap ------------------------------------------------------------------------------------

HEAT_AXES = {"plant.eta": "float64", "plant.M": "float64", "seed": "int64"}


def heat_rows(fell_at=(), settle=lambda e, m, s: 1.0 + e / 10 + s):
    out = []
    for e in (5.0, 10.0, 20.0):
        for m in (0.5, 1.0):
            for s in (0, 1):  # a third axis: pooled
                f = (e, m, s) in fell_at
                out.append(row(**{"plant.eta": e, "plant.M": m, "seed": s, "fell": f,
                                  "settle_time": math.nan if f else settle(e, m, s)}))
    return out


def test_a_heatmap_shows_the_share_that_fell_and_the_median_settle_time(tmp_path, drawn):
    root = make(tmp_path, "h", HEAT_AXES, {
        "gsmpc": heat_rows(fell_at={(20.0, 1.0, 0), (20.0, 1.0, 1), (5.0, 0.5, 1)}),
        "single": heat_rows(settle=lambda e, m, s: 2.0 * (1 + s))})
    with warnings.catch_warnings():  # a cell where no run settled: no "All-NaN slice" warning
        warnings.simplefilter("error", RuntimeWarning)
        assert plot_results(root, out=tmp_path / "figs") == [tmp_path / "figs" / "h-heatmap.png"]
    (fig,) = drawn
    assert fig["size"] == pytest.approx((3.6 * 2 + 1.2, 6.6)) and fig["suptitle"] == "h"
    fell_g, fell_s, settle_g, settle_s = [p for p in fig["panels"] if p["images"]]
    assert fell_g["title"] == "gsmpc: fell (2/6 cells)" and fell_s["title"] == "single: fell (0/6 cells)"
    (z, clim), = fell_g["images"]
    assert z.tolist() == [[0.5, 0.0, 0.0], [0.0, 0.0, 1.0]] and clim == (0.0, 1.0)  # Z[M, eta], seeds pooled
    assert fell_s["images"][0][1] == (0.0, 1.0)  # the same 0..1 scale where none fell
    assert settle_g["title"] == "gsmpc: settle time (grey: never)"
    (z, clim), = settle_g["images"]
    # the median over the seeds that settled; NaN where none did
    assert z[0].tolist() == [1.5, 2.5, 3.5] and z[1][:2].tolist() == [2.0, 2.5] and math.isnan(z[1][2])
    assert clim == (0.0, 3.5)  # one scale for every controller: the largest median
    assert settle_s["images"][0][0].tolist() == [[3.0] * 3] * 2 and settle_s["images"][0][1] == (0.0, 3.5)
    assert fell_g["xlabel"] == "eta [kg/s]" and fell_g["ylabel"] == "M [kg]"
    assert fell_g["xticks"] == ["5", "10", "20"] and fell_g["yticks"] == ["0.5", "1"]
    axes_of = lambda p: (p["xlabel"], p["ylabel"], p["xticks"], p["yticks"])  # noqa: E731
    assert axes_of(settle_g) == axes_of(settle_s) == axes_of(fell_s) == axes_of(fell_g)  # every panel's axes
    bars = [p for p in fig["panels"] if not p["images"]]
    assert [p["colorbar"] for p in bars] == [("share of runs that fell", "single: fell (0/6 cells)"),
                                             ("median settle time [s]", "single: settle time (grey: never)")]
    assert fig["layout"] == "ConstrainedLayoutEngine"
    for panel in (fell_g, fell_s):
        assert [(st["origin"], st["cmap"]) for st in panel["image_style"]] == [("lower", "Reds")]
    for panel in (settle_g, settle_s):
        (st,) = panel["image_style"]
        assert (st["origin"], st["cmap"], st["bad"]) == ("lower", "viridis", to_rgba("#bbbbbb"))  # grey: never
    for panel in (fell_g, fell_s, settle_g, settle_s):
        assert panel["aspect"] == "auto" and panel["xrotation"] == {45.0}
    # one colour bar per row, beside the whole row: the row's panels share its height and one width
    for row, bar in (((fell_g, fell_s), bars[0]), ((settle_g, settle_s), bars[1])):
        (x0, y0, w0, h0), (x1, y1, w1, h1) = (p["box"] for p in row)
        assert (y0, h0, w0) == (y1, h1, w1) and x0 < x1
        assert bar["box"][1] == y0 and bar["box"][3] == h0 and bar["box"][0] > x1 + w1


def test_a_heatmap_where_nothing_settles_keeps_a_unit_scale(tmp_path, drawn):
    everything = {(e, m, s) for e in (5.0, 10.0, 20.0) for m in (0.5, 1.0) for s in (0, 1)}
    root = make(tmp_path, "n", HEAT_AXES, {"gsmpc": heat_rows(fell_at=everything)}, description="none settles")
    plots.heatmap(Results(root), "plant.M", "seed")
    (fig,) = drawn
    fell, settle = [p for p in fig["panels"] if p["images"]]
    assert fell["images"][0][0].tolist() == [[1.0, 1.0], [1.0, 1.0]]  # Z[seed, M], eta pooled
    assert settle["images"][0][1] == (0.0, 1.0) and np.isnan(settle["images"][0][0]).all()
    assert fell["images"][0][1] == (0.0, 1.0)  # the share's scale is 0 .. 1, whatever the data
    assert fell["title"] == "gsmpc: fell (4/4 cells)" and fig["suptitle"] == "none settles"
    assert fell["xlabel"] == "M [kg]" and fell["ylabel"] == "seed"


def test_ticks_are_at_most_nine_per_axis(tmp_path, drawn):
    axes = {"x_d": "float64", "duration": "float64"}
    rows = [row(x_d=float(i), duration=float(j)) for i in range(20) for j in range(9)]
    plots.heatmap(Results(make(tmp_path, "t", axes, {"gsmpc": rows})))
    panel = drawn[0]["panels"][0]
    assert panel["xticks"] == ["0", "3", "6", "9", "12", "15", "18"]  # every ceil(20 / 9) = 3rd
    assert panel["yticks"] == [f"{j}" for j in range(9)]
    assert (panel["xlabel"], panel["ylabel"]) == ("x_d [m]", "duration [s]")


def test_the_labels_of_the_known_keys():
    assert plots._label("plant.eta") == "eta [kg/s]" and plots._label("plant.m") == "m [kg]"
    assert plots._label("plant.l") == "l [m]" and plots._label("initial.x") == "x0 [m]"
    assert plots._label("initial.x_dot") == "x_dot0 [m/s]" and plots._label("controller.horizon") == "controller.horizon"
    assert plots._scale("peak_theta", np.array([math.pi])).tolist() == [180.0]
    assert plots._scale("peak_u", np.array([math.pi])).tolist() == [math.pi]
    assert plots.DEGREES == ("rms_theta", "peak_theta", "final_theta", "initial.theta")


# -- a CDF ----------------------------------------------------------------------------------------

def test_a_cdf_of_each_metric_over_the_runs_that_did_not_fall(tmp_path, drawn):
    gs = [row(seed=s, rms_x=0.1 * (s + 1), rms_theta=math.radians(s + 1), fell=s == 3) for s in range(4)]
    fell = [row(seed=s, fell=True, settle_time=math.nan) for s in range(4)]
    root = make(tmp_path, "mc", {"seed": "int64"}, {"gsmpc": gs, "single": fell}, description="Monte Carlo")
    assert plot_results(root) == [root.parent / "mc-cdf.png"]
    (fig,) = drawn
    assert fig["size"] == pytest.approx((4.2 * 3, 3.2 * 2))
    assert fig["suptitle"] == "Monte Carlo (runs that did not fall; a fall caps the curve below 1)"
    panels = fig["panels"]
    assert [p["xlabel"] for p in panels] == list(plots.CDF_METRICS.values())
    assert all(p["ylabel"] == "share of runs" and p["ylim"] == (0.0, 1.02) for p in panels)
    (g_label, xs, ys), (s_label, s_xs, _) = panels[0]["lines"]
    assert (g_label, s_label) == ("gsmpc (1/4 fell)", "single (4/4 fell)")
    assert xs.tolist() == pytest.approx([0.1, 0.2, 0.3]) and ys.tolist() == [0.25, 0.5, 0.75]  # the fall caps it
    assert len(s_xs) == 0  # every run fell: no curve, the legend says so
    assert panels[0]["legend"] == ["gsmpc (1/4 fell)", "single (4/4 fell)"]
    assert all(p["legend"] is None for p in panels[1:])
    assert panels[1]["lines"][0][1].tolist() == pytest.approx([1.0, 2.0, 3.0])  # rms_theta in degrees
    assert panels[5]["lines"][0][1].tolist() == [1.0, 1.0, 1.0]  # settle time
    c0, c1 = to_rgba("C0")[:3], to_rgba("C1")[:3]
    assert panels[0]["line_style"] == [("None", "-", "steps-post", c0), ("None", "-", "default", c1)]  # a staircase
    assert all(p["grid"] == [(True, 0.3)] for p in panels)
    assert panels[0]["legend_style"] == (0, 8.0, [(c0, "None"), (c1, "None")])
    assert fig["layout"] == "ConstrainedLayoutEngine"


def test_a_cdf_hides_the_panels_it_does_not_need(tmp_path, drawn):
    root = make(tmp_path, "c", {"seed": "int64"}, {"gsmpc": [row(seed=0, peak_u=1.0), row(seed=1, peak_u=math.nan)]})
    plots.cdf(Results(root), metrics=("peak_u", "wall_time", "final_x_err", "iae_x"))
    (fig,) = drawn
    assert fig["size"] == pytest.approx((4.2 * 3, 3.2 * 2))
    assert [p["visible"] for p in fig["panels"]] == [True] * 4 + [False] * 2
    assert [p["xlabel"] for p in fig["panels"][:4]] == ["peak |u| [N]", "wall_time", "final_x_err", "IAE x [m s]"]
    (_, xs, ys), = fig["panels"][0]["lines"]
    assert xs.tolist() == [1.0] and ys.tolist() == [0.5]  # NaN left out, still counted in the share
    plots.cdf(Results(root), metrics=("peak_u",))
    assert drawn[1]["size"] == pytest.approx((4.2 * 3, 3.2))


# -- lines ----------------------------------------------------------------------------------------

def test_lines_of_the_metrics_against_one_axis_with_the_falls_marked(tmp_path, drawn):
    rows = [row(**{"controller.horizon": h, "settle_time": 1.0 + h / 10, "peak_theta": math.radians(h),
                   "step_time_median": h * 1e-6, "fell": h == 20}) for h in (30, 10, 20)]
    root = make(tmp_path, "hz", {"controller.horizon": "int64"}, {"gsmpc": rows}, description="horizon")
    assert plot_results(root) == [root.parent / "hz-line.png"]
    (fig,) = drawn
    assert fig["size"] == pytest.approx((4.4 * 3, 3.4)) and fig["suptitle"] == "horizon"
    settle, peak, step = fig["panels"]
    assert [p["ylabel"] for p in fig["panels"]] == list(plots.LINE_METRICS.values())
    assert all(p["xlabel"] == "controller.horizon" for p in fig["panels"])
    (label, xs, ys), (fell_label, fx, fy) = settle["lines"]
    assert (label, xs.tolist(), ys.tolist()) == ("gsmpc", [10.0, 30.0], [2.0, 4.0])  # sorted by the axis
    assert (fell_label, fx.tolist(), fy.tolist()) == ("gsmpc: fell", [20.0], [0.0])  # a cross at the bottom
    assert peak["lines"][0][2].tolist() == pytest.approx([10.0, 30.0])  # degrees
    assert step["lines"][0][2].tolist() == pytest.approx([10.0, 30.0], abs=1e-9)  # microseconds
    assert settle["legend"] == ["gsmpc", "gsmpc: fell"] and peak["legend"] is None
    c0 = to_rgba("C0")[:3]
    assert settle["line_style"] == [("o", "-", "default", c0), ("x", "None", "default", c0)]  # the fall in its colour
    assert settle["legend_style"] == (0, 8.0, [(c0, "o"), (c0, "x")])
    assert all(p["grid"] == [(True, 0.3)] for p in fig["panels"]) and fig["layout"] == "ConstrainedLayoutEngine"


def test_lines_without_a_fall_have_no_crosses(tmp_path, drawn):
    root = make(tmp_path, "x", {"x_d": "float64"}, {"gsmpc": [row(x_d=1.0), row(x_d=2.0)],
                                                    "single": [row(x_d=1.0), row(x_d=2.0)]}, meta=False)
    plots.line(Results(root), metrics=("peak_u",))
    (fig,) = drawn
    assert fig["size"] == pytest.approx((4.4, 3.4))
    assert [ln[0] for ln in fig["panels"][0]["lines"]] == ["gsmpc", "single"]
    assert fig["panels"][0]["ylabel"] == "peak_u" and fig["panels"][0]["xlabel"] == "x_d"
    with pytest.raises(PlotError) as e:
        plots.line(Results(root), "plant.M")
    assert str(e.value) == "'plant.M' is not an axis of x; axes: x_d"


def test_lines_over_an_angle_axis_are_in_degrees(tmp_path, drawn):
    """An angle axis (initial.theta) is drawn in degrees on x, as in the other figures."""
    rows = [row(**{"initial.theta": math.radians(d), "peak_theta": math.radians(2 * d)}) for d in (20, -10)]
    root = make(tmp_path, "th", {"initial.theta": "float64"}, {"gsmpc": rows})
    plots.line(Results(root), metrics=("peak_theta",))
    (fig,) = drawn
    ((label, xs, ys),) = fig["panels"][0]["lines"]
    assert label == "gsmpc" and xs.tolist() == pytest.approx([-10.0, 20.0]) and ys.tolist() == pytest.approx([-20.0, 40.0])


# -- which figure, and the refusals ---------------------------------------------------------------

def test_auto_picks_the_figure_of_the_axes(tmp_path, roa, drawn):
    heat = make(tmp_path, "h2", HEAT_AXES, {"gsmpc": heat_rows()})
    seeds = make(tmp_path, "s1", {"seed": "int64"}, {"gsmpc": [row(seed=0), row(seed=1)]})
    other = make(tmp_path, "x1", {"x_d": "float64"}, {"gsmpc": [row(x_d=0.0), row(x_d=1.0)]})
    assert plot_results(heat)[0].name == "h2-heatmap.png"
    assert plot_results(seeds)[0].name == "s1-cdf.png"
    assert plot_results(other)[0].name == "x1-line.png"
    assert plot_results(roa, x="initial.theta_dot")[0].name == "roa-heatmap.png"  # an axis asked for: a heatmap
    assert plot_results(roa, y="initial.theta")[0].name == "roa-heatmap.png"
    assert drawn[3]["panels"][0]["xlabel"] == "theta_dot0 [rad/s]" and drawn[3]["panels"][0]["ylabel"] == "theta0 [deg]"
    assert drawn[4]["panels"][0]["xlabel"] == "theta_dot0 [rad/s]"  # y given: x the first other axis
    for kind in ("heatmap", "roa", "cdf", "line"):
        (png,) = plot_results(roa, kind, "initial.theta", "initial.theta_dot", tmp_path / "k")
        assert png == tmp_path / "k" / f"roa-{kind}.png"
    assert [f["path"].name for f in drawn[5:]] == ["roa-heatmap.png", "roa-roa.png", "roa-cdf.png", "roa-line.png"]
    assert drawn[8]["panels"][0]["xlabel"] == "initial.theta"  # line: x as given
    with pytest.raises(PlotError) as e:
        plot_results(roa, "pie")
    assert str(e.value) == "unknown kind 'pie'; valid: auto, heatmap, roa, cdf, line"


def test_two_axes_are_needed_for_a_heatmap_and_must_be_its_own(tmp_path, roa):
    res = Results(roa)
    one = Results(make(tmp_path, "one", {"seed": "int64"}, {"gsmpc": [row(seed=0)]}))
    for draw in (plots.heatmap, plots.region_of_attraction):
        with pytest.raises(PlotError) as e:
            draw(one)
        assert str(e.value) == f"{one.root}: a heatmap needs two axes; this sweep has ['seed'] (try --kind cdf)"
    with pytest.raises(PlotError) as e:
        plots.heatmap(res, "plant.M")
    assert str(e.value) == f"--x 'plant.M' is not an axis of {roa}; axes: initial.theta, initial.theta_dot"
    with pytest.raises(PlotError) as e:
        plots.heatmap(res, None, "plant.M")
    assert str(e.value) == f"--y 'plant.M' is not an axis of {roa}; axes: initial.theta, initial.theta_dot"
    with pytest.raises(PlotError) as e:
        plots.heatmap(res, "initial.theta", "initial.theta")
    assert str(e.value) == "--x and --y are both 'initial.theta'; give two different axes"
    assert plots._check_axes(res, None, None) == ("initial.theta", "initial.theta_dot")
    assert plots._check_axes(res, "initial.theta_dot", None) == ("initial.theta_dot", "initial.theta")


def test_the_results_of_a_dataset(tmp_path):
    rows = [row(seed=0), row(seed=1, fell=True)]
    root = make(tmp_path, "r", {"seed": "int64"}, {"single": rows[:1], "gsmpc": rows}, description="d")
    res = Results(root)
    assert (res.name, res.axes, res.controllers, res.description, res.root) == ("r", ["seed"], ["single", "gsmpc"],
                                                                                "d", root)
    g = res.rows("gsmpc")
    assert g["seed"].tolist() == [0, 1] and g["fell"].tolist() == [False, True]
    assert res.rows("single")["seed"].tolist() == [0] and res.rows("lqr")["seed"].tolist() == []
    assert plots.load(root).name == "r"
    dataset.write_meta(root, {"controllers": ["lqr", "gsmpc"]})  # gsmpc first as listed, then the others
    res = Results(root)
    assert res.controllers == ["gsmpc", "single"] and res.name == "r" and res.description == ""
    assert res.axes == ["seed"]  # no axes in the meta: the columns that are not metrics
    bare = make(tmp_path, "bare", {"x_d": "float64", "seed": "int64"}, {"b": [row(x_d=1.0, seed=0)]}, meta=False)
    res = Results(bare)
    assert (res.name, res.axes, res.controllers, res.meta) == ("bare", ["x_d", "seed"], ["b"], {})


def test_a_folder_that_is_not_a_dataset_is_refused(tmp_path):
    with pytest.raises(PlotError) as e:
        Results(tmp_path / "none.parquet")
    assert str(e.value) == f"{tmp_path / 'none.parquet'}: no such sweep dataset (a folder OUT/NAME.parquet)"
    empty = tmp_path / "empty.parquet"
    empty.mkdir()
    with pytest.raises(PlotError) as e:
        Results(empty)
    assert str(e.value) == f"{empty}: the dataset has no rows"
    broken = tmp_path / "broken.parquet"
    (broken / "controller=gsmpc").mkdir(parents=True)
    (broken / "controller=gsmpc" / "part-1.parquet").write_bytes(b"not parquet")
    with pytest.raises(PlotError) as e:
        Results(broken)
    assert str(e.value).startswith(f"{broken}: cannot read the Parquet dataset: ")
    flat = tmp_path / "flat.parquet"
    flat.mkdir()
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"seed": [0]}), flat / "part-1.parquet")  # rows, but no controller partition
    with pytest.raises(PlotError) as e:
        Results(flat)
    assert str(e.value) == f"{flat}: the dataset has no rows"


def test_a_figure_is_written_atomically_into_a_new_folder(tmp_path):
    plt = plots._pyplot()
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg"
    fig = plt.figure()
    path = plots._save(fig, tmp_path / "a" / "b" / "f.png")
    assert path == tmp_path / "a" / "b" / "f.png" and path.read_bytes()[:8] == PNG
    assert [p.name for p in path.parent.iterdir()] == ["f.png"]
    assert not plt.fignum_exists(fig.number)  # closed


def test_a_heatmaps_settle_scale_is_the_largest_median(tmp_path, drawn):
    root = make(tmp_path, "q", HEAT_AXES, {"gsmpc": heat_rows(settle=lambda e, m, s: 0.1 + e / 100)})
    plots.heatmap(Results(root))
    (_, settle) = [p for p in drawn[0]["panels"] if p["images"]]
    assert settle["images"][0][1] == pytest.approx((0.0, 0.3))  # under a second: not stretched to 1


def test_ticks_of_an_angle_are_degrees_on_either_axis_and_thinned_to_nine(tmp_path, drawn):
    axes = {"x_d": "float64", "initial.theta": "float64"}
    thetas = [math.radians(d) for d in range(0, 50, 5)]  # 10 values
    rows = [row(**{"x_d": 1.0 + i, "initial.theta": th}) for i in range(2) for th in thetas]
    plots.heatmap(Results(make(tmp_path, "d", axes, {"gsmpc": rows})))
    panel = drawn[0]["panels"][0]
    assert panel["yticks"] == ["0", "10", "20", "30", "40"]  # every ceil(10 / 9) = 2nd, in degrees
    assert panel["xticks"] == ["1", "2"] and panel["ylabel"] == "theta0 [deg]"


def test_the_axes_and_name_come_from_the_meta_file(tmp_path):
    root = make(tmp_path, "folder", {"x_d": "float64", "seed": "int64"}, {"gsmpc": [row(x_d=1.0, seed=0)]}, meta=False)
    dataset.write_meta(root, {"name": "the-sweep", "axes": {"seed": "int64", "x_d": "float64"}})
    res = Results(root)
    assert res.name == "the-sweep" and res.axes == ["seed", "x_d"]  # its order, not the columns'
    with pytest.raises(PlotError) as e:
        plots.line(res, "plant.M")
    assert str(e.value) == "'plant.M' is not an axis of the-sweep; axes: seed, x_d"


def test_a_region_of_attraction_is_over_the_initial_tilt_and_rate_by_default(tmp_path, drawn):
    axes = {"seed": "int64", **ROA_AXES}
    rows = [r | {"seed": 0} for r in roa_rows({})]
    res = Results(make(tmp_path, "r3", axes, {"gsmpc": rows}))
    plots.region_of_attraction(res)
    panel = drawn[0]["panels"][0]
    assert (panel["xlabel"], panel["ylabel"]) == ("theta0 [deg]", "theta_dot0 [rad/s]")  # not the first axis
    plots.region_of_attraction(res, "initial.theta_dot", "initial.theta")
    assert (drawn[1]["panels"][0]["xlabel"], drawn[1]["panels"][0]["ylabel"]) == ("theta_dot0 [rad/s]", "theta0 [deg]")
    plot_results(res.root, "roa", "initial.theta_dot", "initial.theta")  # plot_results passes them on
    assert drawn[2]["panels"][0]["xlabel"] == "theta_dot0 [rad/s]" and drawn[2]["panels"][0]["ylabel"] == "theta0 [deg]"
    plot_results(res.root, "line", "initial.theta_dot")
    assert drawn[3]["panels"][0]["xlabel"] == "initial.theta_dot"


def test_a_figure_is_saved_at_110_dpi_cropped_to_its_contents(tmp_path):
    import struct

    plt = plots._pyplot()
    fig = plt.figure(figsize=(4, 4))
    fig.text(0.5, 0.5, "x")
    png = plots._save(fig, tmp_path / "f.png").read_bytes()
    width, height = struct.unpack(">II", png[16:24])
    assert width < 100 and height < 100  # tight: the text, not the 440 x 440 px page
    i = png.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", png[i + 4:i + 13])
    assert unit == 1 and ppm_x == ppm_y == round(110 / 0.0254)
