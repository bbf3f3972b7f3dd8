"""Change detection: 2D signed-distance differencing, 3D voting and pruning, direction, validation."""

from scar3d_core.detect.detect import ChangeObject, DetectConfig, DetectionResult, ViewResult, detect_changes
from scar3d_core.detect.interfaces import FeatureEncoder, Segment, Segmenter

__all__ = [
    "ChangeObject",
    "DetectConfig",
    "DetectionResult",
    "FeatureEncoder",
    "Segment",
    "Segmenter",
    "ViewResult",
    "detect_changes",
]
