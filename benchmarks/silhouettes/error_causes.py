"""Where the error pixels of background subtraction come from, per camera, against the true masks.

Each error pixel of the observed silhouette (``Observer``, 320 px, clean plates) is put in one class:

- extra, ``rim``: next to the true outline (within one pixel) and less than half covered in the
  full-resolution true mask, but not empty (1 of 4 pixel centres at 640 -> 320: the anti-aliased edge);
- extra, ``tie``: exactly half covered (the area-averaged true mask calls it background; the fair IoU
  leaves it undecided);
- extra, ``floor``: on the floor (its ray meets z = 0 in the capture area), neither rim nor tie:
  split by where the classification left it: ``floor/fg`` (the shadow rule called it performer),
  ``floor/hull`` (a shadow candidate the floor test turned into performer), ``floor/clean`` (added
  by the closing, hole filling or smoothing);
- extra, ``other``: the rest;
- missing: ``miss/shadow`` (taken for shadow), ``miss/other``.

Also per camera the IoU, strict and with half-covered pixels undecided (``pipeline.bench.silhouettes.iou``).
Run (SESSION:FRAMES, frames comma-separated; one line per camera and class, summed over the frames)::

    PYTHONPATH=$PWD python benchmarks/silhouettes/error_causes.py SESSION:0,20,40 [...] [outline_alpha=0 ...]

(``NAME=VALUE`` arguments override fields of ``BackgroundConfig``.)
"""

import sys
from pathlib import Path

import cv2
import numpy as np

from pipeline.bench.silhouettes import _coverage
from pipeline.io.session import Session
from pipeline.observe.colour import rgb_to_lab_fast
from pipeline.observe.observations import ObservationConfig, Observer, silhouettes
from pipeline.observe.silhouette import BackgroundConfig, classify

CLASSES = ("rim", "tie", "floor/fg", "floor/hull", "floor/clean", "other", "miss/shadow", "miss/other")


def causes(session: Session, observer: Observer, frame: int) -> np.ndarray:
    """(V, len(CLASSES)) pixel counts of one frame."""
    lab = np.stack([rgb_to_lab_fast(i) for i in observer.images(frame)])
    cfg = observer.config.background
    before = [classify(lab[k], observer.backgrounds_lab[k], cfg) for k in range(len(lab))]
    after: list = []
    masks = silhouettes(
        lab,
        observer.backgrounds_lab,
        cfg,
        observer.config.smooth_radius,
        floor=observer.floor,
        classified=after,
    )
    out = np.zeros((len(lab), len(CLASSES) + 3), np.int64)
    for k in range(len(lab)):
        cov = _coverage(session, k, frame, observer.size)
        t = cov > 0.5
        near = cv2.dilate(t.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        m = masks[k]
        extra = m & ~t
        rim = extra & near & (cov > 0) & (cov < 0.5)
        tie = extra & (cov == 0.5)
        rest = extra & ~rim & ~tie
        on_floor = observer.floor.on_floor[k] if observer.floor is not None else np.zeros_like(m)
        fl = rest & on_floor
        fg0, fg1 = before[k].foreground, after[k].foreground
        row = [
            rim,
            tie,
            fl & fg0,
            fl & fg1 & ~fg0,
            fl & ~fg1,
            rest & ~on_floor,
            ~m & t & after[k].shadow,
            ~m & t & ~after[k].shadow,
        ]
        decided = cov != 0.5
        out[k] = [int(r.sum()) for r in row] + [
            int((m & t).sum()),
            int((m | t).sum()),
            int(((m | t) & decided).sum()),
        ]
    return out


def main() -> None:
    args = [a for a in sys.argv[1:] if "=" not in a]
    overrides = {
        k: type(getattr(BackgroundConfig(), k))(v)
        for k, v in (a.split("=") for a in sys.argv[1:] if "=" in a)
    }
    for spec in args:
        path, frames = spec.rsplit(":", 1)
        session = Session.open(Path(path))
        config = ObservationConfig(
            long_side=320, silhouettes="background", background=BackgroundConfig(**overrides)
        )
        observer = Observer(session, config)
        fr = [int(f) for f in frames.split(",")]
        total = sum(causes(session, observer, f) for f in fr)
        print(f"{Path(path).name} frames {fr}")
        print("  cam   " + " ".join(f"{c:>11}" for c in CLASSES) + "   IoU  IoU(ties undecided)")
        for k, name in enumerate(session.names):
            inter, union, union_d = total[k, -3:]
            print(
                f"  {name:<6}"
                + " ".join(f"{v:>11d}" for v in total[k, :-3])
                + f" {inter / union:.3f} {inter / union_d:.3f}"
            )


if __name__ == "__main__":
    main()
