"""The OWL-ViT / OWLv2 and SAM adapters on tiny randomly initialised models (no weights are
downloaded: the hub is switched off and every load is local)."""

import os

os.environ["HF_HUB_OFFLINE"] = "1"  # before transformers is imported: any download would fail

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from perception.open_vocab import (
    INSTALL_HINT,
    BoxPromptedSegmenter,
    Detection,
    DetectorUnavailableError,
    OpenVocabDetector,
    OpenVocabOptions,
    SegmenterOptions,
    pixel_box,
)

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")
pytest.importorskip("PIL")

IMAGE_SIZE = 64  # model input side, px
PATCH = 16


@pytest.fixture(scope="module", autouse=True)
def no_network() -> Iterator[None]:
    """Any connection attempt (a download) fails the test; set up before the models load."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"a test tried to open a network connection: {args}")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(socket.socket, "connect", refuse)
        mp.setattr(socket.socket, "connect_ex", refuse)
        yield


def _tokenizer() -> "transformers.CLIPTokenizer":
    # character-level BPE vocabulary: "x" inside a word, "x</w>" at its end; the start token must
    # not be id 0 (OWL treats a query whose first id is 0 as padding) and the end token must have
    # the largest id (the text model pools at the argmax id)
    vocab = {"!": 0}
    for ch in "abcdefghijklmnopqrstuvwxyz":
        vocab[ch] = len(vocab)
        vocab[ch + "</w>"] = len(vocab)
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    return transformers.CLIPTokenizer(vocab=vocab, merges=[], pad_token="!", model_max_length=16)


def _owl(model_type: str) -> tuple[object, object]:
    tok = _tokenizer()
    text = {
        "vocab_size": len(tok), "hidden_size": 32, "intermediate_size": 64,
        "num_hidden_layers": 2, "num_attention_heads": 2, "max_position_embeddings": 16,
        "pad_token_id": 0, "bos_token_id": len(tok) - 2, "eos_token_id": len(tok) - 1,
    }
    vision = {
        "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2,
        "num_attention_heads": 2, "image_size": IMAGE_SIZE, "patch_size": PATCH,
    }
    size = {"height": IMAGE_SIZE, "width": IMAGE_SIZE}
    if model_type == "owlv2":
        from transformers.models.owlv2.image_processing_pil_owlv2 import Owlv2ImageProcessorPil

        config = transformers.Owlv2Config(text_config=text, vision_config=vision,
                                          projection_dim=32)
        model = transformers.Owlv2ForObjectDetection(config)
        processor = transformers.Owlv2Processor(Owlv2ImageProcessorPil(size=size), tok)
    else:
        from transformers.models.owlvit.image_processing_pil_owlvit import OwlViTImageProcessorPil

        config = transformers.OwlViTConfig(text_config=text, vision_config=vision,
                                           projection_dim=32)
        model = transformers.OwlViTForObjectDetection(config)
        image_processor = OwlViTImageProcessorPil(size=size, crop_size=size)
        processor = transformers.OwlViTProcessor(image_processor, tok)
    # randomly initialised heads saturate their sigmoids (boxes of zero size on the image edge,
    # scores of exactly 1); scaled down, boxes sit near the patch grid and scores spread out
    with torch.no_grad():
        for p in model.box_head.parameters():
            p.mul_(0.05)
        for p in model.class_head.parameters():
            p.mul_(0.1)
    return model, processor


def _sam() -> tuple[object, object]:
    from transformers.models.sam.image_processing_pil_sam import SamImageProcessorPil

    config = transformers.SamConfig(
        vision_config={
            "hidden_size": 32, "output_channels": 32, "num_hidden_layers": 2,
            "num_attention_heads": 2, "image_size": IMAGE_SIZE, "patch_size": PATCH,
            "window_size": 2, "global_attn_indexes": [1], "num_pos_feats": 16, "mlp_dim": 64,
        },
        prompt_encoder_config={"hidden_size": 32, "image_size": IMAGE_SIZE, "patch_size": PATCH,
                               "mask_input_channels": 4},
        mask_decoder_config={"hidden_size": 32, "mlp_dim": 64, "num_hidden_layers": 2,
                             "num_attention_heads": 2, "iou_head_hidden_dim": 32},
    )
    model = transformers.SamModel(config)
    low_res = IMAGE_SIZE // PATCH * 4
    image_processor = SamImageProcessorPil(
        size={"longest_edge": IMAGE_SIZE}, pad_size={"height": IMAGE_SIZE, "width": IMAGE_SIZE},
        mask_size={"longest_edge": low_res}, mask_pad_size={"height": low_res, "width": low_res},
    )
    return model, transformers.SamProcessor(image_processor)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny checkpoints saved to disk, so the tests load them as a user's model directory."""
    root = tmp_path_factory.mktemp("checkpoints")
    out = {}
    for name, build in (("owlv2", lambda: _owl("owlv2")), ("owlvit", lambda: _owl("owlvit")),
                        ("sam", _sam)):
        torch.manual_seed(0)
        model, processor = build()
        out[name] = root / name
        model.save_pretrained(out[name])  # type: ignore[attr-defined]
        processor.save_pretrained(out[name])  # type: ignore[attr-defined]
    return out


@pytest.fixture(scope="module")
def detectors(checkpoints: dict[str, Path]) -> dict[str, OpenVocabDetector]:
    return {t: OpenVocabDetector.from_pretrained(OpenVocabOptions(str(checkpoints[t])))
            for t in ("owlv2", "owlvit")}


@pytest.fixture(scope="module")
def segmenter(checkpoints: dict[str, Path]) -> BoxPromptedSegmenter:
    return BoxPromptedSegmenter.from_pretrained(SegmenterOptions(str(checkpoints["sam"])))


def _image(height: int, width: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def _manual_detections(det: OpenVocabDetector, rgb: np.ndarray, queries: list[str],
                       threshold: float) -> tuple[list[Detection], np.ndarray]:
    """The model's raw outputs turned into pixel boxes by hand, and every raw score."""
    from PIL import Image

    h, w = rgb.shape[:2]
    inputs = det.processor(text=[[det.prompt(q) for q in queries]], images=Image.fromarray(rgb),
                           truncation=True, return_tensors="pt")
    with torch.no_grad():
        out = det.model(**inputs)
    best = out.logits[0].max(dim=-1)  # over the queries, per box
    scores = torch.sigmoid(best.values).numpy()  # float32 as the processor, so ties sort alike
    labels = best.indices.numpy()
    cx, cy, bw, bh = out.pred_boxes[0].numpy().T  # float32, fractions of the model's input
    # OWLv2 boxes are fractions of the padded square (image at its top-left); OWL-ViT's of the
    # image itself, which it stretched to the square
    sx, sy = (max(h, w), max(h, w)) if det.model_type == "owlv2" else (w, h)
    corners = np.column_stack([(cx - 0.5 * bw) * sx, (cy - 0.5 * bh) * sy,
                               (cx + 0.5 * bw) * sx, (cy + 0.5 * bh) * sy]).astype(np.float64)
    found = []
    for c, s, lab in zip(corners, scores, labels, strict=True):
        box = pixel_box(tuple(c), h, w)
        if s > threshold and box is not None:
            found.append(Detection(box, float(s), queries[int(lab)]))
    found.sort(key=lambda d: d.score, reverse=True)
    return found, scores


@pytest.mark.parametrize("model_type", ["owlv2", "owlvit"])
@pytest.mark.parametrize("shape", [(48, 64), (64, 48), (40, 40)])
def test_boxes_are_in_original_pixels_sorted_and_thresholded(
    detectors: dict[str, OpenVocabDetector], model_type: str, shape: tuple[int, int]
) -> None:
    loaded = detectors[model_type]
    rgb = _image(*shape)
    queries = ["mug", "cutting_board"]
    _, raw = _manual_detections(loaded, rgb, queries, 0.0)
    threshold = float(np.median(raw))  # about half the boxes pass
    det = OpenVocabDetector(loaded.model, loaded.processor,
                            OpenVocabOptions("unused", score_threshold=threshold))
    expected, _ = _manual_detections(det, rgb, queries, threshold)
    got = det.detect(rgb, queries)
    assert got, "the tiny model should give some boxes above its median score"
    assert len(got) < len(raw)
    assert [d.bbox for d in got] == [d.bbox for d in expected]
    assert [d.label for d in got] == [d.label for d in expected]
    assert [d.score for d in got] == [d.score for d in expected]
    scores = [d.score for d in got]
    assert scores == sorted(scores, reverse=True) and min(scores) > threshold
    h, w = shape
    for d in got:
        c0, r0, c1, r1 = d.bbox
        assert 0 <= c0 < c1 <= w and 0 <= r0 < r1 <= h
        assert d.label in queries


def test_owlv2_pads_bottom_right_so_boxes_scale_by_the_longer_side(
    detectors: dict[str, OpenVocabDetector]
) -> None:
    # a white 48 x 64 image fills the top 48 of the 64 rows of the model's input; the rest is the
    # padding, so normalised y is a fraction of 64 px, not 48
    proc = detectors["owlv2"].processor
    pv = proc(images=np.full((48, 64, 3), 255, np.uint8), return_tensors="np")["pixel_values"][0]
    assert pv.shape == (3, IMAGE_SIZE, IMAGE_SIZE)
    white, pad = pv[:, :48, :], pv[:, 48:, :]
    assert np.all(white > 1.5) and np.all(pad < -1.4)
    assert np.allclose(white.std(axis=(1, 2)), 0.0, atol=1e-5)
    assert np.allclose(pad.std(axis=(1, 2)), 0.0, atol=1e-5)


def test_owlv2_boxes_in_the_padding_are_dropped(detectors: dict[str, OpenVocabDetector]) -> None:
    # near-grid boxes of a 4 x 4 patch model on a 48 x 64 image: the last patch row of the padded
    # square lies wholly below the image (dropped), the third straddles its bottom edge (clipped)
    for model_type, kept in (("owlv2", 12), ("owlvit", 16)):
        loaded = detectors[model_type]
        det = OpenVocabDetector(loaded.model, loaded.processor, OpenVocabOptions(score_threshold=0))
        got = det.detect(_image(48, 64), ["mug"])
        assert len(got) == kept, model_type
        assert max(d.bbox[3] for d in got) == 48


def test_prompt_turns_underscores_into_spaces() -> None:
    assert OpenVocabDetector.prompt("cutting_board") == "a photo of a cutting board"


def test_bad_detector_inputs_raise_value_error(detectors: dict[str, OpenVocabDetector]) -> None:
    det = detectors["owlv2"]
    rgb = _image(48, 64)
    with pytest.raises(ValueError, match="uint8"):
        det.detect(rgb.astype(np.float32), ["mug"])
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        det.detect(rgb[:, :, 0], ["mug"])
    with pytest.raises(ValueError, match="empty"):
        det.detect(rgb[:0], ["mug"])
    with pytest.raises(ValueError, match="non-empty list"):
        det.detect(rgb, [])
    with pytest.raises(ValueError, match="non-empty list"):
        det.detect(rgb, "mug")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="non-empty string"):
        det.detect(rgb, ["mug", " _ "])
    with pytest.raises(ValueError, match="score_threshold"):
        OpenVocabDetector(det.model, det.processor, OpenVocabOptions(score_threshold=1.5))


def test_missing_or_wrong_checkpoints_raise_a_clear_error(
    tmp_path: Path, checkpoints: dict[str, Path]
) -> None:
    with pytest.raises(DetectorUnavailableError, match="no local directory or cached copy"):
        OpenVocabDetector.from_pretrained(OpenVocabOptions(str(tmp_path / "missing")))
    with pytest.raises(DetectorUnavailableError, match="local_files_only=False"):
        BoxPromptedSegmenter.from_pretrained(SegmenterOptions("handover-tests/no-such-model"))
    with pytest.raises(DetectorUnavailableError, match="not OWL-ViT or OWLv2"):
        OpenVocabDetector.from_pretrained(OpenVocabOptions(str(checkpoints["sam"])))
    with pytest.raises(DetectorUnavailableError, match="not SAM"):
        BoxPromptedSegmenter.from_pretrained(SegmenterOptions(str(checkpoints["owlv2"])))
    # a config without its weights
    partial = tmp_path / "no-weights"
    partial.mkdir()
    (partial / "config.json").write_text((checkpoints["owlv2"] / "config.json").read_text())
    with pytest.raises(DetectorUnavailableError, match="cannot load the model"):
        OpenVocabDetector.from_pretrained(OpenVocabOptions(str(partial)))


def test_missing_libraries_name_the_pip_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "transformers", None)  # makes `import transformers` fail
    with pytest.raises(DetectorUnavailableError, match="transformers is missing") as err:
        OpenVocabDetector.from_pretrained(OpenVocabOptions("anything"))
    assert INSTALL_HINT in str(err.value)
    with pytest.raises(DetectorUnavailableError, match=r"handover-executive\[real\]"):
        BoxPromptedSegmenter.from_pretrained(SegmenterOptions("anything"))


def test_modules_import_without_torch() -> None:
    code = ("import sys; sys.modules['torch'] = None; sys.modules['transformers'] = None; "
            "import perception.open_vocab, perception.real_detection, perception.tabletop; "
            "assert 'torch' not in [m for m, v in sys.modules.items() if v is not None]")
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", code], cwd=root, check=True, timeout=60)


@pytest.mark.parametrize("shape", [(48, 64), (64, 48)])
def test_sam_mask_has_the_image_shape_and_is_the_best_scored(
    segmenter: BoxPromptedSegmenter, shape: tuple[int, int]
) -> None:
    from PIL import Image

    rgb = _image(*shape, seed=1)
    bbox = (5, 10, 30, 40)
    mask = segmenter.segment(rgb, bbox)
    assert mask.shape == shape and mask.dtype == np.bool_
    inputs = segmenter.processor(images=Image.fromarray(rgb),
                                 input_boxes=[[[float(v) for v in bbox]]], return_tensors="pt")
    assert inputs["input_boxes"].shape == (1, 1, 4)
    with torch.no_grad():
        out = segmenter.model(pixel_values=inputs["pixel_values"],
                              input_boxes=inputs["input_boxes"].float())
    assert out.pred_masks.shape[2] == 3  # three candidate masks
    masks = segmenter.processor.post_process_masks(out.pred_masks, inputs["original_sizes"],
                                                   inputs["reshaped_input_sizes"])[0]
    best = int(out.iou_scores[0, 0].argmax())
    assert np.array_equal(mask, masks[0, best].numpy())


def test_sam_box_prompt_scales_with_the_longer_side(segmenter: BoxPromptedSegmenter) -> None:
    # SAM resizes the longer side to the model's input: a 32 x 48 image becomes 43 x 64 (rounded)
    inputs = segmenter.processor(images=_image(32, 48), input_boxes=[[[3.0, 6.0, 24.0, 30.0]]],
                                 return_tensors="pt")
    assert inputs["reshaped_input_sizes"][0].tolist() == [43, 64]
    scale = np.array([64 / 48, 43 / 32, 64 / 48, 43 / 32])
    assert np.allclose(inputs["input_boxes"][0, 0].numpy(), np.array([3, 6, 24, 30]) * scale)
    assert segmenter.segment(_image(32, 48), (3, 6, 24, 30)).shape == (32, 48)


def test_bad_segmenter_inputs_raise_value_error(segmenter: BoxPromptedSegmenter) -> None:
    rgb = _image(48, 64)
    with pytest.raises(ValueError, match="outside"):
        segmenter.segment(rgb, (70, 0, 80, 10))
    with pytest.raises(ValueError, match="empty"):
        segmenter.segment(rgb, (10, 10, 10, 20))
    with pytest.raises(ValueError, match="col0"):
        segmenter.segment(rgb, (1, 2, 3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="uint8"):
        segmenter.segment(rgb.astype(np.int16), (0, 0, 10, 10))


@pytest.mark.parametrize(
    ("corners", "expected"),
    [((1.2, 2.7, 5.1, 6.0), (1, 2, 6, 6)), ((-3.0, -1.0, 4.5, 100.0), (0, 0, 5, 10)),
     ((12.0, 0.0, 14.0, 3.0), None), ((2.0, 2.0, 2.0, 5.0), None),
     ((2.9999999, 1.0000001, 6.0000001, 4.9999999), (3, 1, 6, 5))],
)
def test_pixel_box_covers_and_clips(corners: tuple, expected: tuple | None) -> None:
    assert pixel_box(corners, height=10, width=10) == expected


def test_hub_is_offline() -> None:
    from huggingface_hub import constants

    assert os.environ.get("HF_HUB_OFFLINE") == "1" and constants.HF_HUB_OFFLINE
