"""The demo's report, assembled from what the demo produced: the observations, perception's
outcome, the plan, the episode's result and the metrics. The ground truth appears only where the
report compares (the true graph; detections named after the scene's blocks by the scorer)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from scl.core.observation import Observation
from scl.core.scene import SceneSpec
from scl.execution.result import EpisodeResult
from scl.objects.catalog import SHAPE_NAMES
from scl.planning.plan import Plan
from scl.report.cloud import view_data
from scl.report.graph_svg import GraphEdge, GraphNode, layered_graph_svg
from scl.report.overlay import segmentation_overlay
from scl.report.page import ReportContent, TimelineAction, write_report
from scl.viz import save_png, side_by_side


def _overlay_file(out: Path, name: str, observation: Observation, detections) -> str:
    labels = [f"{k}:{SHAPE_NAMES[d.class_index]}" for k, d in enumerate(detections)]
    clouds = [d.points_world for d in detections]
    panels = [segmentation_overlay(f, clouds, labels) for f in observation.frames]
    path = out / f"{name}_segmentation.png"
    save_png(side_by_side(panels), path)
    return path.name


def predicted_graph_svg(plan: Plan, detections, named: Mapping[int, int]) -> str:
    """The predicted graph with the detections named after the scene's blocks (unnamed ones
    numbered from 1000), levels from the plan."""
    level = {s.target_object: s.level for s in plan.steps}

    def node_id(k: int) -> int:
        return named.get(k, 1000 + k)

    nodes = [
        GraphNode(node_id(k), SHAPE_NAMES[d.class_index], level.get(k, 0))
        for k, d in enumerate(detections)
    ]
    edges = [
        GraphEdge(node_id(a), node_id(b), c)
        for a, b, c in plan.extra.get("graph", {}).get("edge_confidence", [])
    ]
    return layered_graph_svg(nodes, edges, "Predicted from the images")


def true_graph_svg(target: SceneSpec) -> str:
    levels = target.meta.get("levels") or [0] * len(target.objects)
    nodes = [GraphNode(o.id, o.shape, lv) for o, lv in zip(target.objects, levels, strict=True)]
    edges = [GraphEdge(a, b) for a, b in target.dependencies]
    return layered_graph_svg(nodes, edges, "Ground truth (physics contacts)")


def timeline(plan: Plan, result: EpisodeResult) -> list[TimelineAction]:
    """The executed actions, numbered by the plan step they carried out."""
    step_of = {s.initial_object: s for s in plan.steps}
    actions = []
    for a in result.actions:
        step = step_of.get(a.object_id)
        number = str(step.step + 1) if step is not None else "·"
        label = number if a.kind == "place" else f"{number}{a.kind[0]}"
        level = step.level if step is not None and a.kind == "place" else None
        actions.append(TimelineAction(a.arm, label, level, a.kind, a.success, a.start_s, a.end_s))
    return actions


def summary_rows(metrics: Mapping) -> list[tuple[str, str]]:
    """The metrics in words (``metrics.json`` keeps the raw keys)."""
    m = metrics
    rows = [
        (
            "The structure",
            f"{m['objects']} blocks on {m['levels']} levels, "
            f"{m['dependencies']} resting contacts, {m['bridges']} bridge(s)",
        ),
        ("The cameras", f"{m['sensors']} sensors, {m['colors']} block colours"),
    ]
    if "target_detections" in m:
        rows += [
            (
                "Perception found",
                f"{m['target_detections']} blocks in the structure and "
                f"{m['initial_detections']} on the table; the scorer could name "
                f"{m['target_objects_named']} and {m['initial_objects_named']}",
            ),
            ("Classes right", f"{m['classes_right']} of the named detections"),
            (
                "Dependency graph",
                ("exactly right" if m["graph_exact"] else "not exact")
                + f" (precision {m['edge_precision']:.2f}, recall {m['edge_recall']:.2f})",
            ),
        ]
    rows += [
        ("The plan", f"{m['plan_steps']} steps on {m['plan_levels']} levels"),
        (
            "Built",
            f"{round(m['completion'] * m['objects'])} of {m['objects']} blocks in place "
            f"({m['steps_per_object']:.2f} pick-and-place actions per block)",
        ),
    ]
    if m.get("position_error_mean_m") is not None:
        rows.append(("Mean position error", f"{1000 * m['position_error_mean_m']:.1f} mm"))
    loop = (
        f"closed loop: {m['observations']} looks, {m['corrections']} corrections"
        if m["closed_loop"]
        else "open loop"
    )
    rows += [
        ("The robot", f"{m.get('robots', 1)} arm(s), {loop}; {m['robot_sim_s']:.0f} s simulated"),
        (
            "Time on this machine",
            f"perception {m['perception_s']:.1f} s, graph and plan "
            f"{m['graph_and_plan_s']:.2f} s, execution {m['execute_wall_s']:.0f} s",
        ),
    ]
    if m.get("execution_failure"):
        rows.append(("Stopped short", str(m["execution_failure"])))
    return rows


def write_demo_report(
    out: Path,
    *,
    observations: Mapping[str, Observation],
    outcome,
    target: SceneSpec,
    plan: Plan,
    result: EpisodeResult,
    metrics: Mapping,
    named_targets: Mapping[int, int],
    images: Mapping[str, str],
    notes: list[str],
) -> Path:
    """Write the demo's ``index.html`` (and its segmentation images) into ``out``."""
    overlays, views, graphs = {}, {}, [("true", true_graph_svg(target))]
    if outcome is not None:  # the learned method's perception (the oracle perceives nothing)
        scenes = {
            "The target structure": ("target", outcome.target_objects),
            "The blocks on the table": ("initial", outcome.initial_objects),
        }
        for title, (name, found) in scenes.items():
            overlays[title] = _overlay_file(out, name, observations[name], found)
            views[title] = view_data(found)
        graphs.insert(
            0, ("predicted", predicted_graph_svg(plan, outcome.target_objects, named_targets))
        )
    captions = {
        "building": "The robot building the structure, from a camera beside the table",
        "built": "The built structure (cameras 0 and 1)",
        "target": "The target's camera images (colour, depth, simulator instances)",
        "initial": "The table's camera images",
    }
    n, placed = metrics["objects"], round(metrics["completion"] * metrics["objects"])
    return write_report(
        out,
        ReportContent(
            title="scl demo",
            verdict=(
                f"Built: all {n} blocks in place."
                if metrics["success"]
                else f"{placed} of {n} blocks in place."
            ),
            verdict_ok=bool(metrics["success"]),
            summary=summary_rows(metrics),
            overlays=overlays,
            views=views,
            graphs=graphs,
            timeline=timeline(plan, result),
            images={k: (v, captions.get(k, k)) for k, v in images.items()},
            notes=notes,
            files=["target.json", "initial.json", "plan.json", "result.json", "metrics.json"],
        ),
    )
