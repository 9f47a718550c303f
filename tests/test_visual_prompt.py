import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.visual_prompt import draw_visual_prompt, grid_cells


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 300), st.integers(0, 200), st.integers(10, 300), st.integers(10, 250),
       st.integers(2, 8))
def test_cells_tile_the_box_row_major(c0: int, r0: int, w: int, h: int, n: int) -> None:
    box = (c0, r0, c0 + w, r0 + h)
    cells = grid_cells(box, n)
    assert cells.shape == (n * n, 4)
    area = ((cells[:, 2] - cells[:, 0]) * (cells[:, 3] - cells[:, 1])).sum()
    assert area == w * h
    # cell 1 is top-left, cell n is top-right, cell n*n bottom-right
    assert tuple(cells[0, :2]) == (c0, r0)
    assert cells[n - 1, 2] == c0 + w and cells[n - 1, 1] == r0
    assert tuple(cells[-1, 2:]) == (c0 + w, r0 + h)


def test_prompt_draws_and_masks() -> None:
    rgb = np.full((480, 640, 3), 128, np.uint8)
    prompt = draw_visual_prompt(rgb, (200, 150, 400, 330), n=5)
    assert prompt.n_cells == 25
    assert not np.array_equal(prompt.image, rgb)
    assert np.array_equal(rgb, np.full((480, 640, 3), 128, np.uint8))  # input untouched
    m = prompt.cells_mask((1, 25))
    c0, r0, c1, r1 = prompt.cell_boxes[0]
    assert m[r0:r1, c0:c1].all()
    assert m.sum() == sum(
        (b[2] - b[0]) * (b[3] - b[1]) for b in prompt.cell_boxes[[0, 24]])
    with pytest.raises(ValueError, match="outside"):
        prompt.cells_mask((26,))


def test_bad_inputs() -> None:
    with pytest.raises(ValueError):
        grid_cells((10, 10, 10, 20), 5)
    with pytest.raises(ValueError):
        grid_cells((0, 0, 10, 10), 0)
    with pytest.raises(ValueError):
        draw_visual_prompt(np.zeros((10, 10), np.uint8), (0, 0, 5, 5))
