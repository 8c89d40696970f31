"""Neural networks of SCL: PointNet++ object classifier / scene segmenter, positional encoder,
GATv2 dependency model and the MLP selection baseline, plus plain-PyTorch point-cloud operators
and safetensors model I/O."""

from scl.models.dependency import (
    DependencyModel,
    DependencyModelConfig,
    all_ordered_pairs,
    complete_graph_edges,
    node_features,
    pairs_to_dense,
)
from scl.models.io import load_metadata, load_model, save_model
from scl.models.mlp_baseline import (
    MLPSelectionBaseline,
    MLPSelectionBaselineConfig,
    pad_node_features,
)
from scl.models.ops import ball_query, farthest_point_sample, knn, knn_interpolate
from scl.models.pointnet2 import (
    PointNet2Classifier,
    PointNet2ClassifierConfig,
    PointNet2Segmenter,
    PointNet2SegmenterConfig,
    normalize_to_unit_ball,
)
from scl.models.posenc import PositionalEncoder, PositionalEncoderConfig, geodesic_directions

__all__ = [
    "DependencyModel",
    "DependencyModelConfig",
    "MLPSelectionBaseline",
    "MLPSelectionBaselineConfig",
    "PointNet2Classifier",
    "PointNet2ClassifierConfig",
    "PointNet2Segmenter",
    "PointNet2SegmenterConfig",
    "PositionalEncoder",
    "PositionalEncoderConfig",
    "all_ordered_pairs",
    "ball_query",
    "complete_graph_edges",
    "farthest_point_sample",
    "geodesic_directions",
    "knn",
    "knn_interpolate",
    "load_metadata",
    "load_model",
    "node_features",
    "normalize_to_unit_ball",
    "pad_node_features",
    "pairs_to_dense",
    "save_model",
]
