"""``uav{k}.kml``: KML 2.2, a LineString Placemark (``altitudeMode relativeToGround``) and one
Point Placemark per waypoint."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from jaxswarm.geo.export.common import fmt_number, round_deg
from jaxswarm.geo.export.mission import UavPlan

KML_NS = "http://www.opengis.net/kml/2.2"


def kml_bytes(plan: UavPlan) -> bytes:
    """The KML document of one UAV, UTF-8 with an XML declaration."""
    ET.register_namespace("", KML_NS)

    def sub(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
        el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}")
        if text is not None:
            el.text = text
        return el

    alt = float(plan.drone.height_m)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = sub(root, "Document")
    sub(doc, "name", f"jaxswarm UAV {plan.k}")
    sub(doc, "description", plan.note)
    style = sub(doc, "Style")
    style.set("id", "path")
    line_style = sub(style, "LineStyle")
    sub(line_style, "color", "ff0000ff")
    sub(line_style, "width", "3")
    coords = [
        f"{round_deg(lon)},{round_deg(lat)},{fmt_number(alt)}"
        for lon, lat in plan.lonlat[plan.keep]
    ]
    mark = sub(doc, "Placemark")
    sub(mark, "name", f"UAV {plan.k} path")
    sub(mark, "description", plan.note)
    sub(mark, "styleUrl", "#path")
    line = sub(mark, "LineString")
    sub(line, "altitudeMode", "relativeToGround")
    sub(line, "coordinates", " ".join(coords))
    for j, i in enumerate(plan.keep):
        point_mark = sub(doc, "Placemark")
        row, col = (int(v) for v in plan.cells[i])
        sub(point_mark, "name", f"WP {j + 1}")
        sub(point_mark, "description", f"cell (row {row}, col {col}); photo: {bool(plan.photo[i])}")
        point = sub(point_mark, "Point")
        sub(point, "altitudeMode", "relativeToGround")
        sub(point, "coordinates", coords[j])
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)
