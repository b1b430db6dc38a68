"""Plain numpy specifications of the compiled point filters in filter_kernels, which tests hold them equal to."""
from __future__ import annotations

import numpy as np


def select_points(xyz: np.ndarray, weights: np.ndarray, has_weights: bool, cells: np.ndarray, has_cells: bool,
                  keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """filter_kernels.select_points: the points (and their weights and cells, when present) where `keep` holds."""
    return (xyz[:, keep], weights[keep] if has_weights else np.empty(0),
            cells[keep] if has_cells else np.empty(0, np.int64))
