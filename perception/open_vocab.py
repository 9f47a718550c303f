"""Open-vocabulary detection (OWL-ViT / OWLv2) and box-prompted segmentation (SAM) for a real
camera, as thin adapters over Hugging Face ``transformers``.

``torch``, ``transformers`` and ``pillow`` are imported only when a model is built or run, so this
module imports without them; when they are missing a :class:`DetectorUnavailableError` names the
pip extra that installs them. Nothing here reaches the network unless the caller sets
``local_files_only=False``: by default ``model`` must be a local directory or a model already in
the Hugging Face cache.

Image coordinates: pixels, (col, row) with the origin at the top-left corner of the top-left
pixel; boxes are ``(col0, row0, col1, row1)`` with an exclusive maximum, as
``perception.pointcloud.mask_bbox``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.exceptions import DetectorUnavailableError

INSTALL_HINT = "pip install 'handover-executive[real]'"
"""The pip extra that installs torch, transformers and pillow."""

PROMPT_TEMPLATE = "a photo of a {}"
"""The text query for an object name (the prompt OWL-ViT was trained with)."""

_OWL_MODEL_TYPES = ("owlvit", "owlv2")
_SNAP_PX = 1e-3  # corners this close to a pixel edge are on it, px


@dataclass(frozen=True)
class Detection:
    """One detected box.

    Attributes
    ----------
    bbox : (col0, row0, col1, row1), pixels, exclusive max, clipped to the image, never empty.
    score : detector confidence in [0, 1].
    label : the query (object name) the box answers, as passed to ``detect``.
    """

    bbox: tuple[int, int, int, int]
    score: float
    label: str


@dataclass(frozen=True)
class OpenVocabOptions:
    """Settings of :class:`OpenVocabDetector`.

    Attributes
    ----------
    model : a local directory holding an OWL-ViT or OWLv2 checkpoint, or a Hugging Face model id.
    local_files_only : True never reaches the network (the id must already be in the local cache);
        set False explicitly to allow a download.
    score_threshold : boxes scoring at or below this are dropped, in [0, 1].
    device : torch device the model runs on, e.g. ``"cpu"`` or ``"cuda"``.
    """

    model: str = "google/owlv2-base-patch16-ensemble"
    local_files_only: bool = True
    score_threshold: float = 0.1
    device: str = "cpu"


@dataclass(frozen=True)
class SegmenterOptions:
    """Settings of :class:`BoxPromptedSegmenter`.

    Attributes
    ----------
    model : a local directory holding a SAM checkpoint, or a Hugging Face model id.
    local_files_only : True never reaches the network; set False explicitly to allow a download.
    mask_threshold : logit above which a pixel belongs to the mask.
    device : torch device the model runs on.
    """

    model: str = "facebook/sam-vit-base"
    local_files_only: bool = True
    mask_threshold: float = 0.0
    device: str = "cpu"


def _import_backend() -> tuple[ModuleType, ModuleType]:
    """torch and transformers, or a DetectorUnavailableError naming the extra to install."""
    try:
        import PIL.Image  # noqa: F401 - the processors take PIL images
        import torch
        import transformers
    except ImportError as exc:
        raise DetectorUnavailableError(
            f"real-camera detection needs torch, transformers and pillow ({exc.name} is missing);"
            f" install them with: {INSTALL_HINT}"
        ) from exc
    return torch, transformers


def _load(loader: Any, model: str, local_files_only: bool) -> Any:
    """``loader.from_pretrained(model)``, its missing files turned into DetectorUnavailableError."""
    try:
        return loader.from_pretrained(model, local_files_only=local_files_only)
    except (OSError, ValueError) as exc:  # the hub client raises both for unusable names
        where = "no local directory or cached copy" if local_files_only else "loading failed"
        raise DetectorUnavailableError(
            f"cannot load the model {model!r}: {where} ({exc}). Point the options' model at a"
            " directory holding the checkpoint, or set local_files_only=False to download it once."
        ) from exc


def _check_rgb(rgb: Any) -> tuple[int, int]:
    """(height, width) of a valid (H, W, 3) uint8 image, else ValueError."""
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"rgb must be a numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"rgb is empty, shape {rgb.shape}")
    return int(rgb.shape[0]), int(rgb.shape[1])


def pixel_box(
    corners: tuple[float, float, float, float], height: int, width: int
) -> tuple[int, int, int, int] | None:
    """The pixel box covering continuous corners ``(x0, y0, x1, y1)`` (pixels), clipped to an image
    of ``height`` x ``width``; None when nothing of it lies inside the image.

    Corners within ``_SNAP_PX`` of a pixel edge snap to it, so float32 noise on a box that ends on
    an edge does not add a row or column.
    """
    x0, y0, x1, y1 = corners
    c0 = min(max(math.floor(x0 + _SNAP_PX), 0), width)
    r0 = min(max(math.floor(y0 + _SNAP_PX), 0), height)
    c1 = min(max(math.ceil(x1 - _SNAP_PX), 0), width)
    r1 = min(max(math.ceil(y1 - _SNAP_PX), 0), height)
    if c1 <= c0 or r1 <= r0:
        return None
    return c0, r0, c1, r1


class OpenVocabDetector:
    """Boxes of named objects from an RGB image with OWL-ViT or OWLv2.

    Parameters
    ----------
    model : an ``OwlViTForObjectDetection`` or ``Owlv2ForObjectDetection``.
    processor : the matching ``OwlViTProcessor`` / ``Owlv2Processor``.
    options : threshold and device; ``options.model`` is not read here.
    """

    def __init__(self, model: Any, processor: Any, options: OpenVocabOptions) -> None:
        torch, _ = _import_backend()
        model_type = getattr(model.config, "model_type", None)
        if model_type not in _OWL_MODEL_TYPES:
            raise DetectorUnavailableError(
                f"model type {model_type!r} is not an OWL detector (expected one of"
                f" {_OWL_MODEL_TYPES})"
            )
        if not 0.0 <= options.score_threshold < 1.0:
            raise ValueError(f"score_threshold must be in [0, 1), got {options.score_threshold}")
        self._torch = torch
        self.model = model.to(options.device).eval()
        self.processor = processor
        self.options = options
        self.model_type: str = model_type

    @classmethod
    def from_pretrained(cls, options: OpenVocabOptions) -> OpenVocabDetector:
        """Load the checkpoint ``options.model``; the class is chosen by its config's model type.

        Raises
        ------
        DetectorUnavailableError
            When the libraries are missing, the checkpoint cannot be found (with
            ``local_files_only``: not on disk) or it is not OWL-ViT / OWLv2.
        """
        _, tf = _import_backend()
        name, offline = options.model, options.local_files_only
        config = _load(tf.AutoConfig, name, offline)
        if config.model_type == "owlv2":
            model_cls, proc_cls = tf.Owlv2ForObjectDetection, tf.Owlv2Processor
        elif config.model_type == "owlvit":
            model_cls, proc_cls = tf.OwlViTForObjectDetection, tf.OwlViTProcessor
        else:
            raise DetectorUnavailableError(
                f"{name!r} is a {config.model_type!r} model, not OWL-ViT or OWLv2"
            )
        return cls(_load(model_cls, name, offline), _load(proc_cls, name, offline), options)

    @staticmethod
    def prompt(query: str) -> str:
        """The text prompt for an object name: ``"mug_handle"`` -> ``"a photo of a mug handle"``."""
        return PROMPT_TEMPLATE.format(query.replace("_", " ").strip())

    def detect(self, rgb: NDArray[np.uint8], queries: list[str]) -> list[Detection]:
        """Boxes of the queried objects, best first.

        Parameters
        ----------
        rgb : (H, W, 3) uint8 image.
        queries : object names, e.g. ``["mug", "cutting_board"]``; each box gets the name it
            scores highest for.

        Returns
        -------
        Detections scoring above ``options.score_threshold``, in the original image's pixels,
        sorted by score (highest first). Boxes wholly outside the image are dropped.

        Raises
        ------
        ValueError
            When the image is not (H, W, 3) uint8 or a query is empty.
        """
        from PIL import Image

        torch = self._torch
        height, width = _check_rgb(rgb)
        if isinstance(queries, str) or not queries:
            raise ValueError("queries must be a non-empty list of object names")
        if not all(isinstance(q, str) and q.replace("_", " ").strip() for q in queries):
            raise ValueError(f"every query must be a non-empty string, got {queries!r}")
        # truncation: a long name must not overflow the text model's positions (16 for OWL)
        inputs = self.processor(
            text=[[self.prompt(q) for q in queries]],
            images=Image.fromarray(np.ascontiguousarray(rgb)),
            truncation=True,
            return_tensors="pt",
        ).to(self.options.device)
        with torch.no_grad():
            outputs = self.model(**inputs)
        # (height, width) of the original image: the processors map the normalised boxes to it,
        # OWLv2 through the square it padded the image to (bottom and right) before resizing.
        results = self.processor.post_process_grounded_object_detection(
            outputs, threshold=self.options.score_threshold, target_sizes=[(height, width)]
        )[0]
        boxes = results["boxes"].detach().cpu().numpy().astype(np.float64)
        scores = results["scores"].detach().cpu().numpy().astype(np.float64)
        labels = results["labels"].detach().cpu().numpy()
        detections = []
        for corners, score, label in zip(boxes, scores, labels, strict=True):
            box = pixel_box(tuple(corners), height, width)
            if box is not None:
                detections.append(Detection(box, float(score), queries[int(label)]))
        detections.sort(key=lambda d: d.score, reverse=True)
        return detections


class BoxPromptedSegmenter:
    """The mask of the object inside a box, with the Segment Anything Model (SAM).

    Parameters
    ----------
    model : a ``SamModel``.
    processor : the matching ``SamProcessor``.
    options : mask threshold and device; ``options.model`` is not read here.
    """

    def __init__(self, model: Any, processor: Any, options: SegmenterOptions) -> None:
        torch, _ = _import_backend()
        model_type = getattr(model.config, "model_type", None)
        if model_type != "sam":
            raise DetectorUnavailableError(f"model type {model_type!r} is not SAM")
        self._torch = torch
        self.model = model.to(options.device).eval()
        self.processor = processor
        self.options = options

    @classmethod
    def from_pretrained(cls, options: SegmenterOptions) -> BoxPromptedSegmenter:
        """Load the SAM checkpoint ``options.model``.

        Raises
        ------
        DetectorUnavailableError
            When the libraries are missing, the checkpoint cannot be found or it is not SAM.
        """
        _, tf = _import_backend()
        name, offline = options.model, options.local_files_only
        config = _load(tf.AutoConfig, name, offline)
        if config.model_type != "sam":
            raise DetectorUnavailableError(f"{name!r} is a {config.model_type!r} model, not SAM")
        return cls(_load(tf.SamModel, name, offline), _load(tf.SamProcessor, name, offline),
                   options)

    def segment(
        self, rgb: NDArray[np.uint8], bbox: tuple[int, int, int, int]
    ) -> NDArray[np.bool_]:
        """The object's mask for a box prompt.

        Parameters
        ----------
        rgb : (H, W, 3) uint8 image.
        bbox : (col0, row0, col1, row1), pixels, exclusive max; clipped to the image.

        Returns
        -------
        (H, W) bool mask at the image's resolution: of SAM's candidate masks, the one with the
        highest predicted IoU. It may reach outside the box.

        Raises
        ------
        ValueError
            When the image is not (H, W, 3) uint8 or the box is empty or outside the image.
        """
        from PIL import Image

        torch = self._torch
        height, width = _check_rgb(rgb)
        if len(bbox) != 4:
            raise ValueError(f"bbox must be (col0, row0, col1, row1), got {bbox!r}")
        c0, r0, c1, r1 = (float(v) for v in bbox)
        box = pixel_box((c0, r0, c1, r1), height, width)
        if box is None:
            raise ValueError(f"bbox {bbox} is empty or outside the {width}x{height} image")
        inputs = self.processor(
            images=Image.fromarray(np.ascontiguousarray(rgb)),
            input_boxes=[[[float(v) for v in box]]],
            return_tensors="pt",
        )
        pixel_values = inputs["pixel_values"].to(self.options.device)
        boxes = inputs["input_boxes"].to(self.options.device, dtype=pixel_values.dtype)
        with torch.no_grad():
            outputs = self.model(pixel_values=pixel_values, input_boxes=boxes,
                                 multimask_output=True)
        # low-resolution logits -> unpadded, original-size masks
        masks = self.processor.post_process_masks(
            outputs.pred_masks.cpu(), inputs["original_sizes"], inputs["reshaped_input_sizes"],
            mask_threshold=self.options.mask_threshold,
        )[0]  # (n_boxes=1, n_masks, H, W)
        best = int(torch.argmax(outputs.iou_scores[0, 0]).item())
        return masks[0, best].numpy().astype(bool)
