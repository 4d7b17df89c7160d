"""The topology's sketch: the vehicle's parts as boxes, mechanical links as solid lines and
electrical links as dashed blue lines, drawn as SVG from the parts the vehicle has (battery,
generator, whether the engine drives the wheels, a CVT or a gearbox ...)."""
from __future__ import annotations

from html import escape

_W, _H = 118, 46  # box size [px]


def _layout(vehicle) -> tuple[dict, list]:
    """Boxes ``{key: (column, row, label)}`` and links ``[(a, b, 'mech' | 'elec')]``."""
    d = vehicle.data.get("drivetrain", {})
    gearbox = ("CVT" if "cvt_ratio_min" in d else
               f"gearbox ({len(d['gear_ratios'])} speeds)" if "gear_ratios" in d else "reduction gear")
    # by the parts the vehicle has: no battery (conventional), an engine that drives no wheel
    # (series genset), an engine and a generator both on the wheels' side (power split)
    drives = vehicle.powertrain.engine_drives_wheels
    if vehicle.battery is None:
        boxes = {"fuel": (0, 0, "fuel tank"), "eng": (1, 0, "engine"), "gb": (2, 0, gearbox),
                 "fd": (3, 0, "final drive"), "wh": (4, 0, "wheels")}
        links = [("fuel", "eng", "fuel"), ("eng", "gb", "mech"), ("gb", "fd", "mech"), ("fd", "wh", "mech")]
    elif not drives:
        boxes = {"fuel": (0, 0, "fuel tank"), "eng": (1, 0, "engine"), "gen": (2, 0, "generator"),
                 "bat": (2, 1, "battery"), "mot": (3, 0, "motor"), "fd": (4, 0, gearbox), "wh": (5, 0, "wheels")}
        links = [("fuel", "eng", "fuel"), ("eng", "gen", "mech"), ("gen", "mot", "elec"), ("bat", "mot", "elec"),
                 ("bat", "gen", "elec"), ("mot", "fd", "mech"), ("fd", "wh", "mech")]
    elif vehicle.generator is not None:
        boxes = {"fuel": (0, 0, "fuel tank"), "eng": (1, 0, "engine"), "pg": (2, 0, "planetary gear"),
                 "gen": (2, 1, "generator (MG1)"), "mot": (3, 1, "motor (MG2)"), "bat": (2.5, 2, "battery"),
                 "fd": (3, 0, "final drive"), "wh": (4, 0, "wheels")}
        links = [("fuel", "eng", "fuel"), ("eng", "pg", "mech"), ("pg", "gen", "mech"), ("pg", "fd", "mech"),
                 ("mot", "fd", "mech"), ("fd", "wh", "mech"), ("gen", "bat", "elec"), ("mot", "bat", "elec")]
    else:  # parallel: engine and motor on one shaft
        clutch = "clutch" if d.get("engine_clutch", True) else "(no clutch)"
        boxes = {"fuel": (0, 0, "fuel tank"), "eng": (1, 0, "engine"), "cl": (2, 0, clutch),
                 "mot": (3, 1, "motor"), "bat": (2, 1, "battery"), "gb": (3, 0, gearbox),
                 "fd": (4, 0, "final drive"), "wh": (5, 0, "wheels")}
        links = [("fuel", "eng", "fuel"), ("eng", "cl", "mech"), ("cl", "gb", "mech"), ("mot", "gb", "mech"),
                 ("bat", "mot", "elec"), ("gb", "fd", "mech"), ("fd", "wh", "mech")]
    return boxes, links


def topology_svg(vehicle) -> str:
    """The sketch of ``vehicle``'s topology as an SVG document (a string)."""
    boxes, links = _layout(vehicle)
    dx, dy, pad = 150, 80, 14
    pos = {k: (pad + c * dx, pad + 28 + r * dy) for k, (c, r, _) in boxes.items()}
    width = int(pad * 2 + max(c for c, _, _ in boxes.values()) * dx + _W)
    height = int(pad * 2 + 28 + max(r for _, r, _ in boxes.values()) * dy + _H + 22)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="13">',
           f'<text x="{pad}" y="{pad + 10}" font-weight="bold">{escape(vehicle.name)}: {escape(vehicle.topology)} '
           f'topology</text>']
    style = {"mech": 'stroke="#333" stroke-width="3"', "elec": 'stroke="#1f77b4" stroke-width="2" '
             'stroke-dasharray="6,4"', "fuel": 'stroke="#8c564b" stroke-width="2"'}
    for a, b, kind in links:
        (xa, ya), (xb, yb) = pos[a], pos[b]
        out.append(f'<line x1="{xa + _W / 2}" y1="{ya + _H / 2}" x2="{xb + _W / 2}" y2="{yb + _H / 2}" '
                   f'{style[kind]}/>')
    fills = {"fuel": "#f4e7dc", "bat": "#dceaf7"}
    for k, (_, _, label) in boxes.items():
        x, y = pos[k]
        out.append(f'<rect x="{x}" y="{y}" width="{_W}" height="{_H}" rx="6" fill="{fills.get(k, "#f2f2f2")}" '
                   f'stroke="#555"/><text x="{x + _W / 2}" y="{y + _H / 2 + 4}" text-anchor="middle">'
                   f'{escape(label)}</text>')
    y = height - 8
    out.append(f'<line x1="{pad}" y1="{y - 4}" x2="{pad + 30}" y2="{y - 4}" {style["mech"]}/>'
               f'<text x="{pad + 36}" y="{y}">mechanical</text>'
               f'<line x1="{pad + 130}" y1="{y - 4}" x2="{pad + 160}" y2="{y - 4}" {style["elec"]}/>'
               f'<text x="{pad + 166}" y="{y}">electrical</text>'
               f'<line x1="{pad + 260}" y1="{y - 4}" x2="{pad + 290}" y2="{y - 4}" {style["fuel"]}/>'
               f'<text x="{pad + 296}" y="{y}">fuel</text>')
    out.append("</svg>")
    return "".join(out)
