"""``uav{k}.waypoints``: the mission as QGC WPL 110 text.

mavlink.io "Mission Plain-Text File Format": tab-separated ``index, current, frame, command,
p1..p4, lat, lon, alt, autocontinue``; line 0 is the home position. The format has no comments.
"""

from __future__ import annotations

from jaxswarm.geo.export.common import fmt_number, round_deg
from jaxswarm.geo.export.mission import MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, UavPlan


def wpl_text(plan: UavPlan, photo_stop_s: float) -> str:
    """The WPL 110 file of one UAV (``photo_stop_s``: seconds held per photo)."""
    lon0, lat0 = plan.lonlat[0]
    home = [
        0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, round_deg(lat0), round_deg(lon0)
    ]  # fmt: skip
    lines = ["QGC WPL 110", "\t".join(fmt_number(v) for v in [*home, 0, 1])]
    for n, item in enumerate(plan.mission_items(photo_stop_s), start=1):
        row = [n, 0, item["frame"], item["command"], *item["params"], 1]
        lines.append("\t".join(fmt_number(v) for v in row))
    return "\n".join(lines) + "\n"
