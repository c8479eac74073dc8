"""Evaluating written characters the paper's way.

- :mod:`.drawing` — drawings (ink polylines), the shared raster canvas, the IoU, the picture;
- :mod:`.geometry` — exact areas of pen ink by scanlines (``iou_of_drawings(method="geometry")``);
- :mod:`.metrics` — distances between drawings, joint-angle errors, summaries and tables;
- :mod:`.trials` — autonomous trials scored against the upper layer's recording
  (imports the learning side; not loaded here).
"""

from .drawing import (
    DEFAULT_PEN_WIDTH,
    DEFAULT_PX_PER_M,
    IOU_METHODS,
    MAX_CANVAS_PIXELS,
    OUTPUT_BGR,
    REFERENCE_BGR,
    Canvas,
    as_drawing,
    ink_area,
    ink_polylines,
    iou,
    iou_of_drawings,
    rasterize,
    save_comparison_png,
)
from .metrics import (
    METRIC_COLUMNS,
    METRICS,
    angular_error_mse,
    angular_error_signed_sum,
    markdown_table,
    mean_std,
    mean_symmetric_distance,
    summarize,
)

__all__ = [
    "DEFAULT_PEN_WIDTH",
    "DEFAULT_PX_PER_M",
    "IOU_METHODS",
    "MAX_CANVAS_PIXELS",
    "METRICS",
    "METRIC_COLUMNS",
    "OUTPUT_BGR",
    "REFERENCE_BGR",
    "Canvas",
    "angular_error_mse",
    "angular_error_signed_sum",
    "as_drawing",
    "ink_area",
    "ink_polylines",
    "iou",
    "iou_of_drawings",
    "markdown_table",
    "mean_std",
    "mean_symmetric_distance",
    "rasterize",
    "save_comparison_png",
    "summarize",
]
