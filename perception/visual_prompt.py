"""The paper's visual prompt: a numbered N x N grid over the object's bounding box.

Cells are numbered 1..N^2 row by row from the top-left (Set-of-Mark style labels), so a
vision-language model can name object parts by index.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass
class VisualPrompt:
    """The annotated image and the pixel box of every cell.

    ``cell_boxes[k]`` is (col0, row0, col1, row1), max exclusive, of cell ``k + 1``.
    """

    image: NDArray[np.uint8]
    bbox: tuple[int, int, int, int]
    n: int
    cell_boxes: NDArray[np.int64]

    @property
    def n_cells(self) -> int:
        return self.n * self.n

    def cells_mask(self, cells: tuple[int, ...]) -> NDArray[np.bool_]:
        """Union of the named cells as an image mask."""
        h, w = self.image.shape[:2]
        out = np.zeros((h, w), dtype=bool)
        for c in cells:
            if not 1 <= c <= self.n_cells:
                raise ValueError(f"cell {c} outside 1..{self.n_cells}")
            c0, r0, c1, r1 = self.cell_boxes[c - 1]
            out[r0:r1, c0:c1] = True
        return out


def grid_cells(bbox: tuple[int, int, int, int], n: int) -> NDArray[np.int64]:
    """Split ``bbox`` (col0, row0, col1, row1) into n x n cells, row-major from the top-left."""
    if n < 1:
        raise ValueError(f"grid size must be >= 1, got {n}")
    c0, r0, c1, r1 = bbox
    if c1 <= c0 or r1 <= r0:
        raise ValueError(f"degenerate bounding box {bbox}")
    cols = np.linspace(c0, c1, n + 1).round().astype(np.int64)
    rows = np.linspace(r0, r1, n + 1).round().astype(np.int64)
    boxes = [
        (cols[j], rows[i], cols[j + 1], rows[i + 1]) for i in range(n) for j in range(n)
    ]
    return np.asarray(boxes, dtype=np.int64)


def square_box(
    bbox: tuple[int, int, int, int], shape: tuple[int, int], pad: float = 0.08
) -> tuple[int, int, int, int]:
    """Pad the detector's box by ``pad`` of its size and clip it to the image."""
    c0, r0, c1, r1 = bbox
    pc = int(round((c1 - c0) * pad)) + 1
    pr = int(round((r1 - r0) * pad)) + 1
    h, w = shape
    return max(0, c0 - pc), max(0, r0 - pr), min(w, c1 + pc), min(h, r1 + pr)


def draw_visual_prompt(
    rgb: NDArray[np.uint8], bbox: tuple[int, int, int, int], n: int = 5
) -> VisualPrompt:
    """Draw the numbered grid over ``bbox`` on a copy of ``rgb``.

    Labels get a dark halo under a light fill so they stay legible on any background, with a
    font scaled to the cell size.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    box = square_box(bbox, rgb.shape[:2])
    cells = grid_cells(box, n)
    img = np.ascontiguousarray(rgb.copy())
    c0, r0, c1, r1 = box
    for k in range(n + 1):
        x = int(round(c0 + (c1 - c0) * k / n))
        y = int(round(r0 + (r1 - r0) * k / n))
        cv2.line(img, (x, r0), (x, r1 - 1), (0, 0, 0), 3)
        cv2.line(img, (c0, y), (c1 - 1, y), (0, 0, 0), 3)
        cv2.line(img, (x, r0), (x, r1 - 1), (255, 255, 0), 1)
        cv2.line(img, (c0, y), (c1 - 1, y), (255, 255, 0), 1)
    cell_px = min((c1 - c0) / n, (r1 - r0) / n)
    scale = float(np.clip(cell_px / 40.0, 0.3, 1.2))
    thick = max(1, int(round(scale * 2)))
    for idx, (a, b, c, d) in enumerate(cells, start=1):
        text = str(idx)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        org = (int((a + c - tw) / 2), int((b + d + th) / 2))
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2,
                    cv2.LINE_AA)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick,
                    cv2.LINE_AA)
    return VisualPrompt(image=img, bbox=box, n=n, cell_boxes=cells)
