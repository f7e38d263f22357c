"""The observations of a frame: silhouettes, their distance maps, CIELab images and backgrounds.

- :class:`FrameObservations`: one frame stacked over its views, what every likelihood reads.
- :func:`silhouettes`: the one way a silhouette is made from an image and its background (thesis
  6.1): foreground in CIELab with the shadow tolerance, morphological clean-up, then the
  outward-then-inward fast-marching smoothing (:mod:`pipeline.observe.silhouette`).
- :class:`Observer`: a session's frames at tracking resolution. Every camera image is downscaled
  (area averaging) so its longer side is ``long_side`` pixels and the camera is rescaled
  consistently (:meth:`pipeline.camera.model.Camera.resized`, pixel-centre convention); the
  backgrounds are the session's clean plates or, where a camera has none, the temporal median of
  frames sampled over the clip (:func:`pipeline.io.session.estimate_background`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.camera.model import Camera
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress
from pipeline.io.session import Session, estimate_background
from pipeline.observe.colour import rgb_to_lab_fast
from pipeline.observe.distance import outside_distance
from pipeline.observe.silhouette import BackgroundConfig, clean_mask, foreground_lab, smooth_silhouette

log = logging.getLogger(__name__)


def silhouettes(images_lab: Sequence[np.ndarray], backgrounds_lab: Sequence[np.ndarray],
                config: BackgroundConfig, smooth_radius: float) -> np.ndarray:
    """Per view: foreground against the background in CIELab, cleaned up, then smoothed (6.1).

    Parameters
    ----------
    images_lab, backgrounds_lab : per view (H, W, 3) CIELab images and backgrounds.
    config : thresholds and clean-up; smooth_radius : smoothing radius, pixels (0 = off).

    Returns
    -------
    (Vw, H, W) bool silhouettes.
    """
    out = []
    for il, bl in zip(images_lab, backgrounds_lab, strict=True):
        m = clean_mask(foreground_lab(il, bl, config), config)
        out.append(smooth_silhouette(m, smooth_radius) if smooth_radius > 0 else m)
    return np.stack(out)


@dataclass
class FrameObservations:
    """The observations of one frame, stacked over ``Vw`` views.

    Attributes
    ----------
    masks : (Vw, H, W) bool observed silhouettes.
    lab : (Vw, H, W, 3) float32 observed images in CIELab, or ``None`` (silhouette-only).
    background_lab : (Vw, H, W, 3) float32 mean backgrounds in CIELab, or ``None``.
    distance_method : ``"edt"`` (exact, fast) or ``"fmm"`` for the outside distance maps.
    """

    masks: np.ndarray
    lab: np.ndarray | None = None
    background_lab: np.ndarray | None = None
    distance_method: str = "edt"
    _dist: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        m = np.asarray(self.masks)
        if m.ndim == 2:
            m = m[None]
        if m.ndim != 3:
            raise InputError(f"expected (Vw, H, W) masks, got {m.shape}", field="masks")
        self.masks = m.astype(bool)
        for name in ("lab", "background_lab"):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.asarray(a, dtype=np.float32)
            if a.ndim == 3:
                a = a[None]
            if a.shape != self.masks.shape + (3,):
                raise InputError(f"expected {self.masks.shape + (3,)}, got {a.shape}", field=name)
            setattr(self, name, np.ascontiguousarray(a))

    @classmethod
    def from_images(cls, images: Sequence[np.ndarray], backgrounds: Sequence[np.ndarray],
                    config: BackgroundConfig | None = None, smooth_radius: float = 2.0,
                    distance_method: str = "edt") -> FrameObservations:
        """Observations from camera images and clean plates (or temporal medians), one per view.

        ``images``, ``backgrounds``: per view ``(H, W, 3)`` sRGB (uint8 or float in [0, 1]). The
        silhouettes come from background subtraction in CIELab with the shadow tolerance, clean-up
        and the outward-then-inward smoothing (6.1); images and backgrounds are kept in Lab.
        """
        if len(images) != len(backgrounds) or not len(images):
            raise InputError(f"{len(images)} images but {len(backgrounds)} backgrounds", field="backgrounds")
        labs = [rgb_to_lab_fast(np.asarray(im)) for im in images]
        bgs = [rgb_to_lab_fast(np.asarray(bg)) for bg in backgrounds]
        for v, (il, bl) in enumerate(zip(labs, bgs, strict=True)):
            if il.shape != bl.shape:
                raise InputError(f"view {v}: image {il.shape} and background {bl.shape} differ",
                                 field="backgrounds")
        masks = silhouettes(labs, bgs, config or BackgroundConfig(), smooth_radius)
        return cls(masks=masks, lab=np.stack(labs), background_lab=np.stack(bgs),
                   distance_method=distance_method)

    @property
    def n_views(self) -> int:
        return int(self.masks.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.masks.shape[2]), int(self.masks.shape[1])

    @property
    def dist_out(self) -> np.ndarray:
        """(Vw, H, W) float32 outside distance of each observed silhouette (``D_s``), cached."""
        if self._dist is None:
            h, w = self.masks.shape[1:]
            diag = float(np.hypot(h, w))
            d = np.stack([outside_distance(m, self.distance_method) for m in self.masks])
            self._dist = np.where(np.isfinite(d), d, diag).astype(np.float32)
        return self._dist

    def require_colour(self, who: str) -> None:
        if self.lab is None or self.background_lab is None:
            raise InputError(f"{who} needs the observed Lab images and backgrounds", field="lab")

    def support(self, margin: float = 0.15) -> list[np.ndarray]:
        """Per view, flat indices of the observed silhouette's bounding box grown by ``margin``."""
        h, w = self.masks.shape[1:]
        out = []
        for m in self.masks:
            ys, xs = np.nonzero(m)
            if len(ys) == 0:
                out.append(np.arange(h * w))
                continue
            my, mx = int(margin * h), int(margin * w)
            y0, y1 = max(0, ys.min() - my), min(h, ys.max() + 1 + my)
            x0, x1 = max(0, xs.min() - mx), min(w, xs.max() + 1 + mx)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            out.append((yy * w + xx).ravel().astype(np.int64))
        return out


def tracking_size(size: tuple[int, int], long_side: int) -> tuple[int, int]:
    """(w, h) with the longer side ``long_side`` (never upscaled), aspect ratio kept."""
    w, h = size
    s = min(1.0, long_side / max(w, h))
    return max(8, int(round(w * s))), max(8, int(round(h * s)))


@dataclass(frozen=True)
class ObservationConfig:
    """How frames become observations.

    Attributes
    ----------
    long_side : the longer image side at tracking resolution, pixels.
    background : background-subtraction thresholds and clean-up.
    smooth_radius : fast-marching smoothing radius of the silhouettes (6.1), pixels; 0 = off.
    median_samples : frames sampled for a temporal-median background where no clean plate exists.
    """

    long_side: int = 320
    background: BackgroundConfig = BackgroundConfig()
    smooth_radius: float = 1.5
    median_samples: int = 25

    def __post_init__(self) -> None:
        if not 16 <= self.long_side <= 4096:
            raise InputError(f"must be in [16, 4096], got {self.long_side}", field="long_side")
        if self.smooth_radius < 0:
            raise InputError(f"must be >= 0, got {self.smooth_radius}", field="smooth_radius")


class Observer:
    """Turns a session's frames into :class:`FrameObservations` at tracking resolution.

    Attributes
    ----------
    cameras : the cameras rescaled to the tracking resolution (one per view).
    backgrounds_rgb : (Vw, h, w, 3) uint8 clean plates (or temporal medians) at tracking resolution.
    """

    def __init__(
        self, session: Session, config: ObservationConfig | None = None, progress: Progress | None = None
    ) -> None:
        self.session = session
        self.config = config or ObservationConfig()
        sizes = {tuple(c.size) for c in session.cameras}
        # one tracking size for all views (the renderer batches views): the largest camera's
        common = max(sizes, key=lambda s: s[0] * s[1])
        for cam in session.cameras:
            if abs(cam.size[0] / cam.size[1] - common[0] / common[1]) > 0.02 * common[0] / common[1]:
                raise InputError(
                    f"camera {cam.name} is {cam.size[0]}x{cam.size[1]}, another {common[0]}x{common[1]}: "
                    "all cameras must share one aspect ratio",
                    field="calibration",
                )
        self.size = tracking_size(common, self.config.long_side)
        self.cameras: list[Camera] = [c.resized(self.size) for c in session.cameras]
        plates = []
        for i, cam in enumerate(session.cameras):
            bg = session.background(i)
            if bg is None:
                log.info(
                    "camera %s has no clean plate: using the temporal median of %d frames",
                    cam.name,
                    self.config.median_samples,
                )
                bg = estimate_background(session, i, self.config.median_samples, progress=progress)
            plates.append(self._resize(bg))
        self.backgrounds_rgb = np.stack(plates)
        self.backgrounds_lab = np.stack([rgb_to_lab_fast(b) for b in plates])

    def _resize(self, img: np.ndarray) -> np.ndarray:
        return cv2.resize(np.ascontiguousarray(img), self.size, interpolation=cv2.INTER_AREA)

    def images(self, frame: int) -> np.ndarray:
        """(Vw, h, w, 3) uint8 RGB frames at tracking resolution."""
        return np.stack([self._resize(self.session.frame(i, frame)) for i in range(len(self.cameras))])

    def masks(self, images: np.ndarray) -> np.ndarray:
        """(Vw, h, w) bool foreground silhouettes of ``images`` ((Vw, h, w, 3) uint8 RGB)."""
        return self._masks(np.stack([rgb_to_lab_fast(i) for i in images]))

    def _masks(self, images_lab: np.ndarray) -> np.ndarray:
        cfg = self.config
        return silhouettes(images_lab, self.backgrounds_lab, cfg.background, cfg.smooth_radius)

    def observe(self, frame: int, colour: bool = True) -> FrameObservations:
        """The observations of one frame (Lab images only when ``colour``)."""
        if not 0 <= frame < self.session.n_frames:
            raise InputError(f"frame {frame} is outside 0..{self.session.n_frames - 1}", field="frames")
        lab = np.stack([rgb_to_lab_fast(i) for i in self.images(frame)])
        masks = self._masks(lab)
        return FrameObservations(masks, lab if colour else None, self.backgrounds_lab if colour else None)
