"""The observations of a frame: silhouettes, their distance maps, CIELab images and backgrounds.

- :class:`FrameObservations`: one frame stacked over its views, what every likelihood reads.
- :func:`silhouettes`: the one way a silhouette is made from an image and its background (thesis
  6.1): foreground in CIELab with the shadow tolerance, morphological clean-up, then the
  outward-then-inward fast-marching smoothing (:mod:`pipeline.observe.silhouette`).
- :class:`Observer`: a session's frames at tracking resolution. Every camera image is downscaled
  (area averaging) so its longer side is ``long_side`` pixels and the camera is rescaled
  consistently (:meth:`pipeline.camera.model.Camera.resized`, pixel-centre convention). Each
  camera's silhouettes come from one source (:data:`SILHOUETTE_SOURCES`, chosen by
  ``ObservationConfig.silhouettes``): the session's person masks (``SESSION/masks/<cam>/``), or
  background subtraction against its clean plate or, where it has none, the temporal median of
  frames sampled over the clip (:func:`pipeline.io.session.estimate_background`). Background
  subtraction tells shadows from the performer (:func:`pipeline.observe.silhouette.classify`, then
  the floor test of :mod:`pipeline.observe.shadows` where the cameras see the floor z = 0) and
  counts, per camera, the share of the changed pixels the shadow rule removed
  (:meth:`Observer.silhouette_report`, written into the reports of init and track).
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
from pipeline.observe import SILHOUETTE_SOURCES
from pipeline.observe.colour import rgb_to_lab_fast
from pipeline.observe.distance import outside_distance
from pipeline.observe.shadows import FloorMaps, confirm_shadows, hull_checked_fill
from pipeline.observe.silhouette import (
    BackgroundConfig,
    Classified,
    classify,
    clean_mask,
    smooth_silhouette,
    soft_outline,
)

log = logging.getLogger(__name__)



def silhouettes(images_lab: Sequence[np.ndarray], backgrounds_lab: Sequence[np.ndarray],
                config: BackgroundConfig, smooth_radius: float, floor: FloorMaps | None = None,
                classified: list[Classified] | None = None) -> np.ndarray:
    """Per view: foreground against the background in CIELab, cleaned up, then smoothed (6.1).

    Clean-up and smoothing fill gaps and dents but never paint over pixels the classification
    found clearly the plate (:attr:`Classified.unchanged`); the outline then loses the pixels the
    performer covers less than half of (:func:`soft_outline`), and, with ``floor``, what the
    clean-up added on the floor stays only where the other views leave room for a body
    (:func:`hull_checked_fill`).

    Parameters
    ----------
    images_lab, backgrounds_lab : per view (H, W, 3) CIELab images and backgrounds.
    config : thresholds and clean-up; smooth_radius : smoothing radius, pixels (0 = off).
    floor : floor correspondences of the views (:class:`FloorMaps`); shadow candidates are then
        confirmed across views (:func:`confirm_shadows`). None: each view alone.
    classified : if given, receives each view's :class:`Classified` (after the floor test).

    Returns
    -------
    (Vw, H, W) bool silhouettes.
    """
    views = [classify(il, bl, config) for il, bl in zip(images_lab, backgrounds_lab, strict=True)]
    if floor is not None:
        views = confirm_shadows(views, floor)
    if classified is not None:
        classified.extend(views)
    out = []
    for c, il, bl in zip(views, images_lab, backgrounds_lab, strict=True):
        m = clean_mask(c.foreground, config, plate=c.unchanged)
        if smooth_radius > 0:  # the smoothing fills the gaps noise left, not the plate it clearly shows
            m |= smooth_silhouette(m, smooth_radius) & ~c.unchanged
        if config.outline_alpha > 0:
            m = soft_outline(m, il, bl, 2.0 * c.threshold, config.outline_alpha, noise=c.noise)
        out.append(m)
    if floor is not None and floor.cameras and floor.directions is not None:
        out = hull_checked_fill(out, views, floor)
    return np.stack(out)


def smoothed_masks(masks: np.ndarray, smooth_radius: float) -> np.ndarray:
    """Given person masks ``(Vw, H, W)`` bool, smoothed like background-subtraction silhouettes (6.1)."""
    return np.stack([smooth_silhouette(m, smooth_radius) if smooth_radius > 0 else m for m in masks])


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
    silhouettes : where silhouettes come from, one of :data:`SILHOUETTE_SOURCES`.
    floor_shadows : confirm shadow candidates on the floor z = 0 across views
        (:mod:`pipeline.observe.shadows`) where every camera sees the floor.
    """

    long_side: int = 320
    background: BackgroundConfig = BackgroundConfig()
    smooth_radius: float = 1.5
    median_samples: int = 25
    silhouettes: str = "auto"
    floor_shadows: bool = True

    def __post_init__(self) -> None:
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise InputError(f"must be one of {', '.join(SILHOUETTE_SOURCES)}, not {self.silhouettes!r}",
                             field="silhouettes")
        if not 16 <= self.long_side <= 4096:
            raise InputError(f"must be in [16, 4096], got {self.long_side}", field="long_side")
        if self.smooth_radius < 0:
            raise InputError(f"must be >= 0, got {self.smooth_radius}", field="smooth_radius")


class Observer:
    """Turns a session's frames into :class:`FrameObservations` at tracking resolution.

    Attributes
    ----------
    cameras : the cameras rescaled to the tracking resolution (one per view).
    sources : per camera ``"masks"``, ``"plate"`` or ``"median"``: where its silhouettes come from.
    backgrounds_rgb : (Vw, h, w, 3) uint8 clean plates (or temporal medians) at tracking resolution
        (made on first use where every camera has masks).
    floor : :class:`FloorMaps` of the tracking cameras, or None (off, or a camera sees no floor).
    """

    def __init__(
        self, session: Session, config: ObservationConfig | None = None, progress: Progress | None = None
    ) -> None:
        self.session = session
        self.config = config or ObservationConfig()
        self._progress = progress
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
        self.sources = self._choose_sources()
        self._backgrounds_rgb: np.ndarray | None = None
        self._backgrounds_lab: np.ndarray | None = None
        if any(s != "masks" for s in self.sources):
            self._make_backgrounds()
        self.floor: FloorMaps | None = None
        if self.config.floor_shadows and any(s != "masks" for s in self.sources):
            floor = FloorMaps.from_cameras(self.cameras)
            if (floor.seen_fraction > 0.05).all():
                self.floor = floor
            else:
                log.info("not every camera sees the floor z = 0: shadows are judged in each view alone")
        n = len(self.cameras)
        self._shadow_px = np.zeros(n)
        self._changed_px = np.zeros(n)
        self._thresholds: list[list[float]] = [[] for _ in range(n)]

    def _choose_sources(self) -> list[str]:
        """Per camera: ``masks``, ``plate`` or ``median`` (``ObservationConfig.silhouettes``)."""
        mode, session = self.config.silhouettes, self.session
        out = []
        for i, cam in enumerate(session.cameras):
            if mode != "background" and session.has_masks(i):
                out.append("masks")
            elif mode == "masks":
                raise InputError(
                    f"--silhouettes masks: camera {cam.name} has no masks folder (run `mocap segment`, "
                    "or use --silhouettes auto)",
                    path=session.root / "masks" / cam.name,
                )
            else:
                out.append("plate" if session.background_paths[i] is not None else "median")
        log.info("silhouettes (%s): %s", mode, ", ".join(f"{c.name} {s}" for c, s in
                                                          zip(session.cameras, out, strict=True)))
        return out

    def _make_backgrounds(self) -> None:
        plates = []
        for i, cam in enumerate(self.session.cameras):
            bg = self.session.background(i)
            if bg is None:
                log.info(
                    "camera %s has no clean plate: using the temporal median of %d frames",
                    cam.name,
                    self.config.median_samples,
                )
                bg = estimate_background(self.session, i, self.config.median_samples, progress=self._progress)
            plates.append(self._resize(bg))
        self._backgrounds_rgb = np.stack(plates)
        self._backgrounds_lab = np.stack([rgb_to_lab_fast(b) for b in plates])

    @property
    def backgrounds_rgb(self) -> np.ndarray:
        if self._backgrounds_rgb is None:
            self._make_backgrounds()
        return self._backgrounds_rgb  # type: ignore[return-value]

    @property
    def backgrounds_lab(self) -> np.ndarray:
        if self._backgrounds_lab is None:
            self._make_backgrounds()
        return self._backgrounds_lab  # type: ignore[return-value]

    def check_frames(self, frames: Sequence[int]) -> None:
        """Refuse before any work (InputError naming the file and frame) if a mask of ``frames`` is
        missing for a camera whose silhouettes are its masks."""
        for i, src in enumerate(self.sources):
            if src == "masks":
                self.session.check_masks(i, frames)

    def _resize(self, img: np.ndarray) -> np.ndarray:
        return cv2.resize(np.ascontiguousarray(img), self.size, interpolation=cv2.INTER_AREA)

    def images(self, frame: int) -> np.ndarray:
        """(Vw, h, w, 3) uint8 RGB frames at tracking resolution."""
        return np.stack([self._resize(self.session.frame(i, frame)) for i in range(len(self.cameras))])

    def masks(self, images: np.ndarray, frame: int | None = None) -> np.ndarray:
        """(Vw, h, w) bool silhouettes of ``images`` ((Vw, h, w, 3) uint8 RGB) of frame ``frame``
        (needed where a camera's silhouettes are its masks)."""
        return self._masks(np.stack([rgb_to_lab_fast(i) for i in images]), frame)

    def _mask_image(self, cam: int, frame: int) -> np.ndarray:
        """The session's person mask at tracking resolution ((h, w) bool, area-averaged > 1/2)."""
        m = self.session.mask(cam, frame).astype(np.float32)
        return cv2.resize(m, self.size, interpolation=cv2.INTER_AREA) > 0.5

    def _masks(self, images_lab: np.ndarray, frame: int | None) -> np.ndarray:
        cfg = self.config
        n = len(self.cameras)
        out = np.zeros((n,) + images_lab.shape[1:3], bool)
        subtract = [i for i in range(n) if self.sources[i] != "masks"]
        given = [i for i in range(n) if self.sources[i] == "masks"]
        if given:
            if frame is None:
                raise InputError("silhouettes from masks need the frame number", field="frame")
            given_masks = np.stack([self._mask_image(i, frame) for i in given])
            out[given] = smoothed_masks(given_masks, cfg.smooth_radius)
        if subtract:
            classified: list[Classified] = []
            floor = self.floor if len(subtract) == n else None  # the floor test needs every view's pixels
            out[subtract] = silhouettes(images_lab[subtract], self.backgrounds_lab[subtract], cfg.background,
                                        cfg.smooth_radius, floor=floor, classified=classified)
            for i, c in zip(subtract, classified, strict=True):
                self._shadow_px[i] += c.shadow.sum()
                self._changed_px[i] += c.shadow.sum() + c.foreground.sum()
                self._thresholds[i].append(c.threshold)
        return out

    def silhouette_report(self, frames: Sequence[int] | None = None, sample: int = 10) -> dict:
        """Per camera: where its silhouettes came from, and for background subtraction the share of
        the changed pixels the shadow rule removed and the mean threshold; also logged.

        Over the frames observed so far, or, given ``frames``, over up to ``sample`` of them (evenly
        spaced) observed afresh: then the figures do not depend on which frames this process saw (a
        resumed run reports what an uninterrupted one does).
        """
        if frames is not None:
            frames = list(frames)
            self._shadow_px[:] = 0.0
            self._changed_px[:] = 0.0
            self._thresholds = [[] for _ in self.cameras]
            if frames and any(s != "masks" for s in self.sources):
                n = min(sample, len(frames))
                for j in np.unique(np.linspace(0, len(frames) - 1, n).round().astype(int)):
                    self.observe(int(frames[j]), colour=False)
        cams = {}
        for i, cam in enumerate(self.session.cameras):
            row: dict = {"source": self.sources[i]}
            if self.sources[i] != "masks" and self._changed_px[i] > 0:
                row["shadow_removed"] = float(self._shadow_px[i] / self._changed_px[i])
                row["threshold_lab"] = float(np.mean(self._thresholds[i]))
                log.info("camera %s: the shadow rule removed %.1f %% of the changed pixels (threshold %.1f)",
                         cam.name, 100 * row["shadow_removed"], row["threshold_lab"])
            cams[cam.name] = row
        return {"silhouettes": self.config.silhouettes, "shadow_rule": self.config.background.shadow_rule,
                "floor_test": self.floor is not None, "cameras": cams}

    def observe(self, frame: int, colour: bool = True) -> FrameObservations:
        """The observations of one frame (Lab images only when ``colour``)."""
        if not 0 <= frame < self.session.n_frames:
            raise InputError(f"frame {frame} is outside 0..{self.session.n_frames - 1}", field="frames")
        lab = np.stack([rgb_to_lab_fast(i) for i in self.images(frame)])
        masks = self._masks(lab, frame)
        return FrameObservations(masks, lab if colour else None, self.backgrounds_lab if colour else None)
