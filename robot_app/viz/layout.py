"""The viewer's layout (``rerun.blueprint``) and the entity paths every view reads.

Left: the top-down map and, below it, one 3x3 zone image per sensor. Middle: the chosen
sensor's nine zone histograms, laid out as its zones look (tabs: raw counts with the
ambient level; the pre-processed, trimmed histogram against the model's nearest
component mean), under them the deviation probabilities with the threshold. Right: the
state, the commanded velocities, the event log and the fitted models.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

from robot_app.viz.geometry import zone_image_grid

MAP = "map"
SENSORS = "sensors"
HIST_RAW = "hist/raw"
HIST_MODEL = "hist/model"
PROBABILITY = "series/probability"
VELOCITY = "series/velocity"
STATE = "state"
LOG = "log"
MODELS = "models"
TIMELINE_T = "t_s"
TIMELINE_SEQ = "seq"

_PLACE = (
    ("top", "left"),
    ("top", ""),
    ("top", "right"),
    ("", "left"),
    ("", "centre"),
    ("", "right"),
    ("bottom", "left"),
    ("bottom", ""),
    ("bottom", "right"),
)


def part(name: str) -> str:
    """A sensor or obstacle name as one entity path part."""
    return rr.escape_entity_path_part(str(name))


def zone_view_order(roll_deg: float) -> list[tuple[int, str]]:
    """The nine zones in reading order of the 3x3 grid as they look, with a place name."""
    grid = zone_image_grid(roll_deg).ravel()
    out = []
    for k, z in enumerate(grid):
        v, h = _PLACE[k]
        out.append((int(z), " ".join(w for w in (v, h) if w) or "centre"))
    return out


def blueprint(
    sensors: Sequence[str], hist_sensor: str | None, hist_roll_deg: float, has_world: bool
) -> rrb.Blueprint:
    zone_views = []
    if hist_sensor is not None:
        order = zone_view_order(hist_roll_deg)
        raw = [
            rrb.BarChartView(
                origin=f"{HIST_RAW}/z{z}", name=f"z{z} {where}", plot_legend=rrb.Corner2D.RightTop
            )
            for z, where in order
        ]
        model = [
            rrb.BarChartView(
                origin=f"{HIST_MODEL}/z{z}", name=f"z{z} {where}", plot_legend=rrb.Corner2D.RightTop
            )
            for z, where in order
        ]
        zone_views = [
            rrb.Tabs(
                rrb.Grid(*raw, grid_columns=3, name=f"{hist_sensor}: raw counts, ambient"),
                rrb.Grid(*model, grid_columns=3, name=f"{hist_sensor}: pre-processed vs model"),
                active_tab=0,
            )
        ]
    sensor_views = [
        rrb.Spatial2DView(origin=f"{SENSORS}/{part(s)}", name=f"{s} (as it looks)") for s in sensors
    ]
    left = rrb.Vertical(
        rrb.Spatial2DView(
            origin=MAP, name="map (top-down)" + ("" if has_world else ", robot frame")
        ),
        rrb.Horizontal(*sensor_views) if sensor_views else rrb.TextLogView(origin=LOG),
        row_shares=[3, 1],
    )
    middle = rrb.Vertical(
        *zone_views,
        rrb.TimeSeriesView(
            origin=PROBABILITY,
            name="deviation probability (threshold = 1 - target FPR)",
            axis_y=rrb.ScalarAxis(range=(0.0, 1.05)),
            plot_legend=rrb.Corner2D.LeftBottom,
        ),
        row_shares=[2, 1] if zone_views else None,
    )
    right = rrb.Vertical(
        rrb.StateTimelineView(origin=STATE, name="state"),
        rrb.TimeSeriesView(origin=VELOCITY, name="command", plot_legend=rrb.Corner2D.LeftBottom),
        rrb.TextLogView(origin=LOG, name="events"),
        rrb.TextDocumentView(origin=MODELS, name="models"),
        row_shares=[1, 2, 3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, middle, right, column_shares=[4, 4, 3]),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE_T, play_state="following"),
        collapse_panels=True,
    )
