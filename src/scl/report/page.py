"""The report page: one HTML file, its images beside it, its viewer and data inside it."""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from scl.core.outputs import write_text_atomic
from scl.report.graph_svg import LEVEL_COLOURS

_STYLE = """
body{font-family:sans-serif;margin:2em auto;max-width:1400px;color:#222;line-height:1.4}
h1{margin-bottom:.2em} h2{margin-top:1.6em;border-bottom:1px solid #ddd}
img{max-width:100%} table.summary td,table.summary th{text-align:left;padding:.15em 1em .15em 0}
table.summary th{font-weight:normal;color:#555} .row{display:flex;flex-wrap:wrap;gap:2em}
canvas.scl-view{border:1px solid #ccc;cursor:grab;background:#fafafa}
.caption{color:#666;font-size:.9em} .ok{color:#17803d;font-weight:bold}
.bad{color:#b42318;font-weight:bold} pre#selfcheck{display:none}
"""


@dataclass(frozen=True)
class TimelineAction:
    """One bar of the plan's timeline: which arm did what, from when to when (simulated s)."""

    arm: int
    label: str
    level: int | None
    kind: str
    success: bool
    start_s: float
    end_s: float


@dataclass
class ReportContent:
    """Everything the page shows. Image entries are file names beside ``index.html``."""

    title: str
    verdict: str
    verdict_ok: bool
    summary: Sequence[tuple[str, str]]
    overlays: Mapping[str, str] = field(default_factory=dict)
    views: Mapping[str, dict] = field(default_factory=dict)
    graphs: Sequence[tuple[str, str]] = ()
    timeline: Sequence[TimelineAction] = ()
    images: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    notes: Sequence[str] = ()
    files: Sequence[str] = ()


def timeline_svg(actions: Sequence[TimelineAction], width_px: int = 1100) -> str:
    """The executed plan as a Gantt chart: one row per arm, one bar per action, labelled with
    its plan step, coloured by level (grey: not a plan step; hatched red: failed)."""
    if not actions:
        return "<p>No action was executed.</p>"
    arms = sorted({a.arm for a in actions})
    end = max(a.end_s for a in actions) or 1.0
    left, row_h = 60, 34
    scale = (width_px - left - 20) / end
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width_px}" '
        f'height="{len(arms) * row_h + 40}" font-family="sans-serif" font-size="11">',
        "<defs><pattern id='failed' width='6' height='6' patternUnits='userSpaceOnUse' "
        "patternTransform='rotate(45)'><rect width='3' height='6' fill='#d33'/></pattern></defs>",
    ]
    for r, arm in enumerate(arms):
        y = 10 + r * row_h
        parts.append(f'<text x="4" y="{y + 18}">arm {arm}</text>')
        for a in (a for a in actions if a.arm == arm):
            x, w = left + a.start_s * scale, max(2.0, (a.end_s - a.start_s) * scale)
            if not a.success:
                fill = "url(#failed)"
            elif a.level is None:
                fill = "#999"
            else:
                fill = LEVEL_COLOURS[a.level % len(LEVEL_COLOURS)]
            tip = html.escape(f"{a.label} ({a.kind}, {a.start_s:.1f}-{a.end_s:.1f} s)")
            parts.append(
                f'<rect x="{x:.1f}" y="{y}" width="{w:.1f}" height="{row_h - 8}" fill="{fill}" '
                f'stroke="#333"><title>{tip}</title></rect>'
                f'<text x="{x + 3:.1f}" y="{y + 17}" fill="#fff">{html.escape(a.label)}</text>'
            )
    for t in range(0, int(end) + 1, 10 if end <= 200 else 30):
        x = left + t * scale
        y = 14 + len(arms) * row_h
        parts.append(f'<text x="{x:.1f}" y="{y + 10}" fill="#666">{t} s</text>')
    parts.append("</svg>")
    return "\n".join(parts)


def _viewer_js() -> str:
    return resources.files("scl.report").joinpath("viewer.js").read_text(encoding="utf-8")


def render_page(content: ReportContent) -> str:
    """The HTML of the page."""
    e = html.escape
    summary = "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in content.summary)
    verdict_class = "ok" if content.verdict_ok else "bad"
    sections = [
        f"<h1>{e(content.title)}</h1>",
        f'<p class="{verdict_class}">{e(content.verdict)}</p>',
        f'<table class="summary">{summary}</table>',
    ]
    if content.notes:
        sections.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in content.notes) + "</ul>")
    if "building" in content.images:
        src, caption = content.images["building"]
        sections.append(
            f'<h2>The robot at work</h2><img src="{e(src)}" alt="the robot building">'
            f'<p class="caption">{e(caption)}</p>'
        )
    if content.overlays:
        sections.append("<h2>What perception segmented</h2>")
        for name, src in content.overlays.items():
            sections.append(f'<h3>{e(name)}</h3><img src="{e(src)}" alt="{e(name)} segmentation">')
        sections.append(
            "<p class=\"caption\">Each camera's image, dimmed, with every detected block's "
            "fused points projected back in its colour and labelled with its number and class."
            "</p>"
        )
    if content.views:
        sections.append('<h2>In 3-D</h2><div class="row">')
        for k, name in enumerate(content.views):
            sections.append(
                f"<div><h3>{e(name)}</h3><canvas class='scl-view' id='view{k}' width='640' "
                "height='480'></canvas></div>"
            )
        sections.append(
            '</div><p class="caption">The fused point cloud in each detection\'s colour, and '
            "every block's mesh at its estimated pose. Drag to turn, wheel to zoom, "
            "double-click to reset.</p>"
        )
    if content.graphs:
        sections.append('<h2>Which block rests on which</h2><div class="row">')
        sections += [f"<div>{svg}</div>" for _, svg in content.graphs]
        sections.append(
            '</div><p class="caption">An arrow goes from a block to the block it rests on; '
            "predicted edges carry their probability. Rows are the plan's levels; each dashed "
            "frame is an independent substructure, which two arms may build in parallel.</p>"
        )
    if content.timeline:
        sections.append("<h2>The plan, as the robot executed it</h2>")
        sections.append(timeline_svg(content.timeline))
        sections.append(
            '<p class="caption">One row per arm, simulated seconds; bars are numbered by plan '
            "step and coloured by level (grey: a re-grasp, correction or clearing move; "
            "hatched: an action that failed).</p>"
        )
    for key, (src, caption) in content.images.items():
        if key != "building":
            sections.append(f'<h2>{e(caption)}</h2><img src="{e(src)}" alt="{e(key)}">')
    if content.files:
        links = ", ".join(f'<a href="{e(f)}">{e(f)}</a>' for f in content.files)
        sections.append(f"<h2>Files</h2><p>{links}</p>")
    data = json.dumps(list(content.views.values()), separators=(",", ":"))
    script = (
        f"<script>{_viewer_js()}\nconst sclViews = {data};\n"
        "window.addEventListener('load', () => {\n"
        "  sclViews.forEach((d, k) => sclViewer(document.getElementById('view' + k), d));\n"
        "  sclSelfCheck();\n});\n</script>"
    )
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{e(content.title)}</title><style>{_STYLE}</style></head><body>"
        + "\n".join(sections)
        + '<pre id="selfcheck"></pre>'
        + script
        + "</body></html>\n"
    )


def write_report(out: Path, content: ReportContent) -> Path:
    """Write ``out/index.html`` (atomically); the images must already be in ``out``."""
    return write_text_atomic(Path(out) / "index.html", render_page(content))
