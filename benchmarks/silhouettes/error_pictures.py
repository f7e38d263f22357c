"""Pictures of the error pixels of background subtraction against the true masks.

Each argument is SESSION:CAMERA:FRAMES; one PNG per argument in OUT_DIR: the frame beside its errors
(red: extra, orange: extra but half covered in the area-averaged true mask, which the fair IoU leaves
undecided, blue: missing, yellow: performer taken for shadow, teal: shadow removed)::

    PYTHONPATH=$PWD python benchmarks/silhouettes/error_pictures.py OUT_DIR SESSION:3:20,40
"""

import sys
from pathlib import Path

import cv2
import numpy as np

from pipeline.bench.silhouettes import _coverage, iou
from pipeline.io.session import Session
from pipeline.observe.colour import rgb_to_lab_fast
from pipeline.observe.observations import ObservationConfig, Observer, silhouettes
from pipeline.observe.shadows import confirm_shadows
from pipeline.observe.silhouette import classify


def picture(session: Session, observer: Observer, cam: int, frame: int) -> np.ndarray:
    images = observer.images(frame)
    lab = np.stack([rgb_to_lab_fast(i) for i in images])
    cfg = observer.config.background
    views = [classify(lab[k], observer.backgrounds_lab[k], cfg) for k in range(len(images))]
    shadow = confirm_shadows(views, observer.floor)[cam].shadow
    m = silhouettes(lab, observer.backgrounds_lab, cfg, observer.config.smooth_radius, floor=observer.floor)[
        cam
    ]
    cov = _coverage(session, cam, frame, observer.size)
    t = cov > 0.5
    pic = (images[cam] * 0.5).astype(np.uint8)
    pic[m & t] = (images[cam][m & t] * 0.4 + 140).astype(np.uint8)
    pic[shadow & ~t & ~m] = (0, 110, 110)
    pic[shadow & t & ~m] = (255, 255, 0)
    pic[m & ~t] = (255, 0, 0)
    pic[m & (cov == 0.5)] = (255, 160, 0)
    pic[~m & t & ~shadow] = (0, 0, 255)
    row = np.concatenate([images[cam], pic], 1)
    strict, fair = iou(m, cov)
    cv2.putText(
        row,
        f"frame {frame} IoU {fair:.3f} (strict {strict:.3f})",
        (4, 14),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (255, 255, 255),
        1,
    )
    return row


def main() -> None:
    out_dir = Path(sys.argv[1])
    for spec in sys.argv[2:]:
        path, cam, frames = spec.split(":")
        session = Session.open(Path(path))
        observer = Observer(session, ObservationConfig(long_side=320, silhouettes="background"))
        rows = [picture(session, observer, int(cam), int(f)) for f in frames.split(",")]
        stem = Path(path).name.split("_raster")[0].split("_cycles")[0]
        name = f"errors_{stem}_{'cycles_' if 'cycles' in path else ''}cam{cam}.png"
        img = cv2.cvtColor(np.concatenate(rows, 0), cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(out_dir / name), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(name)


if __name__ == "__main__":
    main()
