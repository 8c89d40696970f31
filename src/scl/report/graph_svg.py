"""Dependency graphs as layered drawings (SVG): one row per level, level 0 at the bottom, an
arrow from each block down to the block it rests on, labelled with the edge's probability, and
each independent substructure (a weakly connected component: what two arms may build in
parallel) in a dashed frame of its own."""

from __future__ import annotations

import html
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

#: one colour per level (cycled)
LEVEL_COLOURS = ("#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1", "#76b7b2", "#edc948")
_DX, _DY, _R, _PAD = 64, 78, 17, 26


@dataclass(frozen=True)
class GraphNode:
    """A block of the drawing: its id, a short label (its class) and its level."""

    node_id: int
    label: str
    level: int


@dataclass(frozen=True)
class GraphEdge:
    """``upper`` rests on ``lower``; ``probability`` ``None`` for a ground-truth edge."""

    upper: int
    lower: int
    probability: float | None = None


def components(nodes: Sequence[GraphNode], edges: Sequence[GraphEdge]) -> list[list[int]]:
    """Weakly connected components, each sorted, ordered by their smallest id."""
    parent = {n.node_id: n.node_id for n in nodes}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for e in edges:
        if e.upper in parent and e.lower in parent:
            parent[find(e.upper)] = find(e.lower)
    groups: dict[int, list[int]] = defaultdict(list)
    for n in nodes:
        groups[find(n.node_id)].append(n.node_id)
    return sorted((sorted(g) for g in groups.values()), key=lambda g: g[0])


def _layout(nodes: Sequence[GraphNode], groups: list[list[int]]) -> tuple[dict, list, int, int]:
    """Node id → (x, y) centre; the frames of the components; the drawing's size."""
    level = {n.node_id: n.level for n in nodes}
    top = max(level.values(), default=0)
    pos, frames, x0 = {}, [], _PAD
    for group in groups:
        by_level: dict[int, list[int]] = defaultdict(list)
        for nid in group:
            by_level[level[nid]].append(nid)
        width = max(len(v) for v in by_level.values())
        for lv, ids in by_level.items():
            offset = (width - len(ids)) * _DX / 2
            for j, nid in enumerate(ids):
                pos[nid] = (x0 + offset + j * _DX + _DX / 2, _PAD + (top - lv) * _DY + _DY / 2)
        frames.append((x0 + 4, _PAD / 2, width * _DX - 8, (top + 1) * _DY + _PAD / 2))
        x0 += width * _DX + _PAD / 2
    return pos, frames, int(x0 + _PAD / 2), int((top + 1) * _DY + 2 * _PAD)


def layered_graph_svg(
    nodes: Sequence[GraphNode], edges: Sequence[GraphEdge], title: str = ""
) -> str:
    """The drawing as an SVG document (a string to embed in a page)."""
    groups = components(nodes, edges)
    pos, frames, width, height = _layout(nodes, groups)
    width = max(width, int(_PAD + 7.5 * len(title)), 4 * 70)  # room for the title and legend
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height + 20}" '
        f'viewBox="0 0 {width} {height + 20}" font-family="sans-serif" font-size="11">',
        "<defs><marker id='arrow' viewBox='0 0 10 10' refX='9' refY='5' markerWidth='7' "
        "markerHeight='7' orient='auto-start-reverse'><path d='M0,0 L10,5 L0,10 z' "
        "fill='#444'/></marker></defs>",
        f'<text x="{_PAD / 2}" y="14" font-size="13" font-weight="bold">'
        f"{html.escape(title)}</text>",
    ]
    for k, (x, y, w, h) in enumerate(frames):
        parts.append(
            f'<rect x="{x:.1f}" y="{y + 8:.1f}" width="{w:.1f}" height="{h:.1f}" rx="8" '
            f'fill="none" stroke="#999" stroke-dasharray="5,4"/>'
            f'<text x="{x + 6:.1f}" y="{y + h + 4:.1f}" fill="#777">substructure {k + 1}</text>'
        )
    for e in edges:
        if e.upper not in pos or e.lower not in pos:
            continue
        (x1, y1), (x2, y2) = pos[e.upper], pos[e.lower]
        dx, dy = x2 - x1, y2 - y1
        norm = max((dx * dx + dy * dy) ** 0.5, 1e-9)
        a = (x1 + dx / norm * _R, y1 + dy / norm * _R + 8)
        b = (x2 - dx / norm * (_R + 2), y2 - dy / norm * (_R + 2) + 8)
        parts.append(
            f'<line x1="{a[0]:.1f}" y1="{a[1]:.1f}" x2="{b[0]:.1f}" y2="{b[1]:.1f}" '
            'stroke="#444" stroke-width="1.4" marker-end="url(#arrow)"/>'
        )
        if e.probability is not None:
            mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
            parts.append(
                f'<text x="{mx + 3:.1f}" y="{my:.1f}" fill="#a33">{e.probability:.2f}</text>'
            )
    for n in nodes:
        x, y = pos[n.node_id]
        colour = LEVEL_COLOURS[n.level % len(LEVEL_COLOURS)]
        parts.append(
            f'<circle cx="{x:.1f}" cy="{y + 8:.1f}" r="{_R}" fill="{colour}" stroke="#222"/>'
            f'<text x="{x:.1f}" y="{y + 6:.1f}" text-anchor="middle" fill="#fff" '
            f'font-weight="bold">{n.node_id}</text>'
            f'<text x="{x:.1f}" y="{y + 18:.1f}" text-anchor="middle" fill="#fff" font-size="8">'
            f"{html.escape(n.label)}</text>"
        )
    levels = sorted({n.level for n in nodes})
    for j, lv in enumerate(levels):
        colour = LEVEL_COLOURS[lv % len(LEVEL_COLOURS)]
        parts.append(
            f'<rect x="{_PAD / 2 + j * 70}" y="{height + 4}" width="10" height="10" '
            f'fill="{colour}"/><text x="{_PAD / 2 + j * 70 + 14}" y="{height + 13}">'
            f"level {lv}</text>"
        )
    parts.append("</svg>")
    return "\n".join(parts)
