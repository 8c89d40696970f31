"""The report page's pieces, and the page in a real browser (headless Chromium, where it is
installed: the README's set-up installs Debian's package)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from scl.core.geometry import Pose
from scl.core.observation import CameraFrame, CameraView
from scl.report.browser import check_page, chromium, screenshot
from scl.report.cloud import feature_edges_object, view_data
from scl.report.graph_svg import GraphEdge, GraphNode, components, layered_graph_svg
from scl.report.overlay import project_points, segmentation_overlay
from scl.report.page import ReportContent, TimelineAction, timeline_svg, write_report
from scl.viz import save_png

needs_chromium = pytest.mark.skipif(chromium() is None, reason="chromium is not installed")


def _view(width=64, height=48) -> CameraView:
    K = np.array([[50.0, 0, width / 2], [0, 50.0, height / 2], [0, 0, 1]])
    T = np.eye(4)  # at the origin, looking along +z
    return CameraView("cam", width, height, K, T)


def test_points_project_where_the_pinhole_says():
    uv, inside = project_points(_view(), np.array([[0.1, -0.05, 1.0], [0, 0, -1.0], [5, 0, 1]]))
    assert np.allclose(uv[0], [32 + 5.0, 24 - 2.5]) and inside.tolist() == [True, False, False]


def test_the_overlay_crops_to_the_segments_and_keeps_its_height():
    frame = CameraFrame(_view(), np.full((48, 64, 3), 200, np.uint8), np.ones((48, 64), np.float32))
    image = segmentation_overlay(frame, [np.array([[0.0, 0.0, 1.0]])], ["0:cube"], height_px=120)
    assert image.shape[0] == 120 and image.shape[2] == 3


def test_wireframes_are_the_feature_edges():
    assert feature_edges_object(0).shape == (12, 2, 3)  # a cube's 12 edges
    cylinder = feature_edges_object(1)
    assert np.allclose(np.abs(cylinder[..., 2]), 0.03)  # only the two rims (height 0.06)


class _Detection:
    def __init__(self, class_index, xyz):
        self.class_index = class_index
        self.pose = Pose.from_arrays(xyz, (0, 0, 0, 1))
        self.T_world_object = self.pose.as_matrix()
        self.points_world = np.asarray(xyz) + np.random.default_rng(0).normal(0, 0.01, (50, 3))


def test_view_data_is_millimetres_and_labels():
    data = view_data([_Detection(0, (0.1, 0.0, 0.015))], max_points=20)
    assert len(data["points"]) == 20 and len(data["blocks"][0]["segments"]) == 12
    assert abs(data["points"][0][0] - 100) < 60 and data["blocks"][0]["label"] == "0: cube"


def test_the_graph_drawing_frames_each_substructure():
    nodes = [GraphNode(0, "cube", 0), GraphNode(1, "cube", 1), GraphNode(2, "roof", 0)]
    edges = [GraphEdge(1, 0, 0.93)]
    assert components(nodes, edges) == [[0, 1], [2]]
    svg = ET.fromstring(layered_graph_svg(nodes, edges, "predicted"))
    texts = [t.text for t in svg.iter("{http://www.w3.org/2000/svg}text")]
    assert "0.93" in texts and "substructure 2" in texts and "predicted" in texts
    assert len(list(svg.iter("{http://www.w3.org/2000/svg}circle"))) == 3


def test_the_timeline_has_a_row_per_arm():
    actions = [TimelineAction(0, "1", 0, "place", True, 0.0, 5.0),
               TimelineAction(1, "2", 1, "place", False, 2.0, 9.0)]  # fmt: skip
    svg = ET.fromstring(timeline_svg(actions))
    texts = [t.text for t in svg.iter("{http://www.w3.org/2000/svg}text")]
    assert "arm 0" in texts and "arm 1" in texts


def _page(tmp_path, *, image="pixel.png", script=""):
    save_png(np.zeros((4, 4, 3), np.uint8), tmp_path / "pixel.png")
    content = ReportContent(
        title="test",
        verdict="Built.",
        verdict_ok=True,
        summary=[("a", "b")],
        views={"scene": view_data([_Detection(7, (0.0, 0.0, 0.03))])},
        images={"built": (image, "built")},
    )
    page = write_report(tmp_path, content)
    if script:
        page.write_text(page.read_text().replace("</body>", f"<script>{script}</script></body>"))
    return page


@needs_chromium
def test_the_page_checks_itself_in_chromium(tmp_path):
    good = check_page(_page(tmp_path))
    assert good == {"images": 1, "broken": [], "views": 1, "undrawn": [], "errors": []}
    png = screenshot(tmp_path / "index.html", tmp_path / "shot.png", 800, 600)
    assert png.stat().st_size > 1000


@needs_chromium
def test_the_self_check_catches_a_broken_image_and_a_script_error(tmp_path):
    bad = check_page(_page(tmp_path, image="missing.png", script="nosuchfunction()"))
    assert bad["broken"] == ["missing.png"] and bad["errors"], bad
