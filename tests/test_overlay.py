"""Label overlays and region counts with pixels of no region (label 255, unconfirmed: ignore)."""

from __future__ import annotations

import numpy as np

from jdof_pipe.segmentation.regions import IGNORE, dynamic_count
from jdof_pipe.viz.overlay import label_colors, overlay_labels


def test_pixels_of_no_region_are_drawn_black_and_not_counted() -> None:
    labels = np.zeros((6, 8), np.uint8)
    labels[0:2, 0:2], labels[0:2, 4:6], labels[4:, 4:] = 1, 3, IGNORE
    assert dynamic_count(labels) == 2                                   # regions 1 and 3, not 0 or 255
    rgb = np.full((6, 8, 3), 200, np.uint8)
    out = overlay_labels(rgb, labels, alpha=0.5)
    assert (out[5, 7] == 100).all()                                     # 200 * 0.5 + black * 0.5
    np.testing.assert_array_equal(out[3, 0], np.round(200 * 0.5 + label_colors(1)[0] * 0.5))  # grey static
    assert dynamic_count(np.zeros((3, 3), np.uint8)) == 0
