"""The paper's visual prompt: a numbered N x N grid over the object's bounding box.

Cells are numbered 1..N^2 row by row from the top-left (Set-of-Mark style labels), so a
vision-language model can name object parts by index.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LINE = (255, 255, 0)  # RGB
_MIN_LABEL_PX, _MAX_LABEL_PX = 11.0, 22.0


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


def label_scale(cell_w: float, cell_h: float, digits: int) -> tuple[float, int]:
    """OpenCV font scale and stroke for a cell label of ``digits`` digits.

    The label is about 30 % of the cell's smaller side high (at least 11 px, so it stays legible
    at 640x480, at most 22 px) and at most 60 % of the cell wide, so the object shows through.
    """
    (w1, h1), _ = cv2.getTextSize("0" * digits, _FONT, 1.0, 1)
    height = float(np.clip(0.3 * min(cell_w, cell_h), _MIN_LABEL_PX, _MAX_LABEL_PX))
    scale = height / h1
    if w1 * scale > 0.6 * cell_w:
        scale = max(0.6 * cell_w / w1, _MIN_LABEL_PX / h1)
    return scale, 1 if scale < 0.7 else 2


def draw_visual_prompt(
    rgb: NDArray[np.uint8], bbox: tuple[int, int, int, int], n: int = 5
) -> VisualPrompt:
    """Draw the numbered grid over ``bbox`` on a copy of ``rgb``.

    Lines and labels are light on a dark halo so they stay legible on any background; each
    label sits in its cell's top-left corner, sized to the cell, leaving the centre of the cell
    (and the object under it) visible.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    box = square_box(bbox, rgb.shape[:2])
    cells = grid_cells(box, n)
    img = np.ascontiguousarray(rgb.copy())
    c0, r0, c1, r1 = box
    xs = [min(int(round(c0 + (c1 - c0) * k / n)), c1 - 1) for k in range(n + 1)]
    ys = [min(int(round(r0 + (r1 - r0) * k / n)), r1 - 1) for k in range(n + 1)]
    # every dark halo first, so no halo covers a light line drawn before it
    for colour, thickness in (((0, 0, 0), 2), (_LINE, 1)):
        for x, y in zip(xs, ys, strict=True):
            cv2.line(img, (x, r0), (x, r1 - 1), colour, thickness)
            cv2.line(img, (c0, y), (c1 - 1, y), colour, thickness)
    scale, thick = label_scale((c1 - c0) / n, (r1 - r0) / n, len(str(n * n)))
    for idx, (a, b, _, _) in enumerate(cells, start=1):
        text = str(idx)
        (_, th), _ = cv2.getTextSize(text, _FONT, scale, thick)
        org = (int(a) + 3, int(b) + 3 + th)
        cv2.putText(img, text, org, _FONT, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
        cv2.putText(img, text, org, _FONT, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return VisualPrompt(image=img, bbox=box, n=n, cell_boxes=cells)
