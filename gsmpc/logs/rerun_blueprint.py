"""The Rerun blueprint of a scenario's recording: the layout of its views, and the case view's
camera (what ``gsmpc.logs.rerun_sink.RerunRecorder`` sends with the recording).

A 3D view per case, whose camera frames the cart and the whole pole and follows the cart (the
view's origin is the cart's own frame, ``world/<case>/cart``; see ``case_view``),
a "video" tab with the cases' videos when there are any, the event log, and time series of
``PLOTTED_FIELDS`` with the cases overlaid; timeline ``TIMELINE``.
"""

from __future__ import annotations

import rerun.blueprint as rrb

__all__ = ["TIMELINE", "PLOTTED_FIELDS", "CAMERA_DISTANCE", "CAMERA_HEIGHT", "CAMERA_TARGET_HEIGHT",
           "series_path", "blueprint", "case_view"]

TIMELINE = "sim_time"
#: Fields shown in the blueprint's time-series views, with their y-axis titles.
PLOTTED_FIELDS = (("x", "x [m]"), ("theta", "theta [rad]"), ("u", "u [N]"),
                  ("controller", "controller index"))

#: The case views' camera: distance from the cart along -y [m], height of the eye above the
#: point it looks at [m], and that point's height above the pivot [m]. 2.5 m frames the 1 m
#: pole, the cart and a 1 m force arrow (100 N) with room for a swing, in a quarter of a window.
CAMERA_DISTANCE = 2.5
CAMERA_HEIGHT = 0.6
CAMERA_TARGET_HEIGHT = 0.4

def series_path(case: str, field: str) -> str:
    """Entity path of the time series of ``field`` for ``case``."""
    return f"cases/{case}/{field}"


def blueprint(cases, video_cases=()) -> rrb.Blueprint:
    """The layout sent with a recording of ``cases`` (their videos: ``video_cases``): a 3D view
    per case (and a video tab), the event log, and time series of PLOTTED_FIELDS with the
    cases overlaid, on the timeline TIMELINE."""
    plots = [
        rrb.TimeSeriesView(
            name=title,
            origin="/cases",
            contents=[f"/{series_path(c, field)}" for c in cases],
            plot_legend=rrb.PlotLegend(visible=True),
        )
        for field, title in PLOTTED_FIELDS
    ]
    views = [case_view(c) for c in cases]
    scene: rrb.Container = rrb.Grid(*views, grid_columns=2 if len(views) > 1 else 1, name="3D")
    if video_cases:
        videos = [rrb.Spatial2DView(name=f"case {c} (video)", origin=f"/video/{c}")
                  for c in video_cases]
        scene = rrb.Tabs(scene, rrb.Grid(*videos, grid_columns=2 if len(videos) > 1 else 1, name="video"),
                         active_tab=0)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.TextLogView(name="events", origin="/"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(*plots),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )


def case_view(case: str) -> rrb.Spatial3DView:
    """The 3D view of one case: its scene only, seen from the cart's own frame (the view's origin
    is ``world/<case>/cart``, so the camera moves with the cart), from CAMERA_DISTANCE to the side
    and a little above, so that the cart, the whole pole and the force arrow are in view; the rail
    and the target, outside the cart's subtree, are drawn in the cart's frame too.

    Not a tracked entity: rerun 0.41's native viewer places a tracking eye by the tracked entity's
    bounding box (1.5 x its half-diagonal, re_view_spatial's eye.rs) once the data is in, which put
    the eye 0.36 m from a tracked cart box; an invisible stand-in entity of the right size still
    left the loaded view framing the whole scene. The web viewer, which draws before the data is
    in, kept the blueprint's eye either way. The origin is the same view in both."""
    target = (0.0, 0.0, CAMERA_TARGET_HEIGHT)
    eye = (0.0, -CAMERA_DISTANCE, CAMERA_TARGET_HEIGHT + CAMERA_HEIGHT)
    return rrb.Spatial3DView(
        name=f"case {case} (camera follows the cart)",
        origin=f"/world/{case}/cart",
        contents=f"/world/{case}/**",
        eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=eye, look_target=target,
                                       eye_up=(0.0, 0.0, 1.0)),
    )
