"""``mocap bench real SESSION --run LABEL SUBJECT OUT ...``: tracked runs on real footage, side by side.

Real footage has no ground truth; the evidence ``mocap segment`` leaves in the session stands in for it
(issue #15, item 5). For each run (a SUBJECT of ``mocap init`` and the OUT of ``mocap track``):

- **IoU per camera**: the model's silhouette (the subject's mesh at the tracked pose) against the
  person masks ``SESSION/masks/<cam>/`` (> 127 = person), both at ``--resolution`` (longer side, the
  tracker's default 320; masks area-resized, > 1/2 = person); the mean over the frames per camera, the
  mean over cameras and frames, and the worst frame.
- **Keypoint error**: the distance of the model's landmark points (the subject's fitted offsets,
  :mod:`pipeline.observe.landmark_model`) to the detected landmarks of visibility > 0.5, in pixels at
  each camera's full resolution; median and 90th percentile over frames, views and landmarks, and the
  median per landmark.
- **Leaves the person**: per frame and joint of the skeleton, the views in which the projected joint
  lies inside the mask dilated by ``--dilate`` of the image diagonal (a joint outside the image counts
  as outside); a frame is *left* when some joint is inside in fewer than ``--min-views`` views (the
  issue's target: every joint in >= 3 of 4 views, on every frame).
- **Triangulated landmarks** (once per session, no run): the same keypoint error of each frame's
  landmarks triangulated by RANSAC over views and reprojected: what the detector's agreement between
  views and the calibration allow without a body model.
- **s/frame**: wall-clock seconds per tracked frame from ``OUT/timings.json``, and the frames the
  tracker re-initialised from the landmarks (``OUT/report.json``).

``--sheet PATH.jpg`` writes one contact sheet: every ``--step``-th frame (rows) by camera (column
groups), the runs side by side within each group, the model's contour (green) and the mask's (red)
over the image, cropped per camera to where the person and the models are.

Frames are those every run tracked (the intersection). The figures are what the doc
``docs/real_capture.md`` tabulates.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

KEYPOINT_VISIBILITY = 0.5  # landmarks scored (MediaPipe's visibility)
TARGETS = {"iou_mean": 0.80, "iou_camera": 0.70, "keypoint_median_px": 15.0, "frames_left": 0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "session", type=Path, help="SESSION folder with masks/ and keypoints/ (mocap segment)"
    )
    parser.add_argument(
        "--run",
        nargs=3,
        action="append",
        required=True,
        metavar=("LABEL", "SUBJECT", "OUT"),
        help="a run to measure: its label, SUBJECT (mocap init) and OUT (mocap track); repeat",
    )
    parser.add_argument(
        "--resolution", type=int, default=320, help="longer image side for the IoU (default 320)"
    )
    parser.add_argument(
        "--dilate",
        type=float,
        default=0.02,
        help="mask dilation for the joints-inside test, share of the image diagonal (default "
        "0.02: 44 px at 1080x1920)",
    )
    parser.add_argument(
        "--min-views",
        type=int,
        default=3,
        help="views each joint must be inside the dilated mask in (default 3)",
    )
    parser.add_argument("--sheet", type=Path, help="write the contact sheet (JPEG) here")
    parser.add_argument("--step", type=int, default=10, help="every STEP-th frame on the sheet (default 10)")
    parser.add_argument(
        "--tile", type=int, default=240, help="tile height on the sheet, pixels (default 240)"
    )
    parser.add_argument("--quality", type=int, default=80, help="JPEG quality of the sheet (default 80)")
    parser.add_argument("--calibration", type=Path, help="calibration file if not SESSION/calibration.toml")


class Run:
    """One tracked run: its label, body, frames and poses, and the report's figures."""

    def __init__(self, label: str, subject: Path, out: Path) -> None:
        from pipeline.body.loader import load_body
        from pipeline.core.errors import InputError, MissingInputError
        from pipeline.observe.landmark_model import load_offsets

        self.label, self.subject, self.out = label, Path(subject), Path(out)
        pose_path = self.out / "pose.npz"
        if not pose_path.is_file():
            raise MissingInputError("no pose.npz (run `mocap track` into this folder first)", path=pose_path)
        self.body = load_body(self.subject)
        try:
            with np.load(pose_path, allow_pickle=False) as z:
                self.frames = np.asarray(z["frames"], dtype=np.int64)
                self.poses = np.asarray(z["poses"], dtype=np.float64)
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"unreadable poses ({exc})", path=pose_path) from None
        if self.poses.shape != (len(self.frames), self.body.skeleton.n_dofs):
            dofs = self.body.skeleton.n_dofs
            raise InputError(f"poses of shape {self.poses.shape} for a {dofs}-DOF subject", path=pose_path,
                             field="poses")  # fmt: skip
        self.offsets = load_offsets(self.subject, self.body.skeleton)
        self.report = _read_json(self.out / "report.json")
        self.timings = _read_json(self.out / "timings.json")

    def pose(self, frame: int) -> np.ndarray:
        return self.poses[int(np.searchsorted(self.frames, frame))]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _full_masks(session, frame: int) -> list[np.ndarray]:
    return [session.mask(c, frame) for c in range(session.n_cameras)]


def _resized_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    import cv2

    return cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5


def measure_run(run: Run, session, frames: np.ndarray, keypoints, *, resolution: int, dilate: float,
                min_views: int) -> dict:  # fmt: skip
    """The figures of one run over ``frames`` (module docstring)."""
    import cv2

    from pipeline.body.kinematics import joint_positions
    from pipeline.observe.landmark_model import MODEL_INDICES, MODEL_LANDMARKS, model_points
    from pipeline.observe.observations import tracking_size
    from pipeline.track.overlay import model_silhouettes

    cams = session.cameras
    size = tracking_size(max((tuple(c.size) for c in cams), key=lambda s: s[0] * s[1]), resolution)
    small = [c.resized(size) for c in cams]
    sk = run.body.skeleton
    poses = np.stack([run.pose(f) for f in frames])
    joints = joint_positions(poses, sk)  # (F, J, 3)
    points = model_points(poses, sk, run.offsets)  # (F, L, 3)
    faces = run.body.mesh.faces
    radius = np.array([dilate * float(np.hypot(*c.size)) for c in cams])
    iou = np.zeros((len(frames), len(cams)))
    kp_err = np.full((len(frames), len(cams), len(MODEL_INDICES)), np.nan)
    inside = np.zeros((len(frames), sk.n_joints, len(cams)), dtype=bool)
    for k, f in enumerate(frames):
        verts = run.body.pose_vertices(poses[k : k + 1])[0]
        model = model_silhouettes(verts, faces, small)
        masks = _full_masks(session, int(f))
        xy, vis = keypoints.frame(int(f))
        for c, cam in enumerate(cams):
            m = _resized_mask(masks[c], size)
            iou[k, c] = (model[c] & m).sum() / max(int((model[c] | m).sum()), 1)
            px, depth = cam.project_with_depth(points[k])
            e = np.linalg.norm(px - xy[c, MODEL_INDICES], axis=-1)
            e[(vis[c, MODEL_INDICES] <= KEYPOINT_VISIBILITY) | (depth <= 0)] = np.nan
            kp_err[k, c] = e
            # distance of every pixel to the nearest person pixel (0 inside the mask)
            dist = cv2.distanceTransform((~masks[c]).astype(np.uint8), cv2.DIST_L2, 5)
            uv, zj = cam.project_with_depth(joints[k])
            w, h = cam.size
            ok = (zj > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
            ij = np.round(np.nan_to_num(uv)).astype(int)
            ij[:, 0] = np.clip(ij[:, 0], 0, w - 1)
            ij[:, 1] = np.clip(ij[:, 1], 0, h - 1)
            inside[k, :, c] = ok & (dist[ij[:, 1], ij[:, 0]] <= radius[c])
    views_in = inside.sum(-1)  # (F, J)
    left = (views_in < min(min_views, len(cams))).any(axis=1)
    worst_joint = np.array(sk.joint_names)[np.argmin(views_in, axis=1)]
    names = session.names
    landmark_names = [n for n, _, _ in MODEL_LANDMARKS]
    finite = np.isfinite(kp_err)
    timings = run.timings
    per_frame_s = [s for s in timings.get("per_frame_seconds", []) if s is not None]
    reinit = run.report.get("keypoints", {}).get("reinitialised_frames", [])
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmin(iou)), iou.shape))
    return {
        "label": run.label,
        "subject": str(run.subject),
        "out": str(run.out),
        "likelihoods": run.report.get("settings", {}).get("likelihoods"),
        "silhouettes": run.report.get("settings", {}).get("silhouettes"),
        "frames": len(frames),
        "iou_per_camera": {n: round(float(v), 3) for n, v in zip(names, iou.mean(0), strict=True)},
        "iou_mean": round(float(iou.mean()), 3),
        "iou_worst": {
            "value": round(float(iou[worst]), 3),
            "frame": int(frames[worst[0]]),
            "camera": names[worst[1]],
        },
        "keypoint_median_px": round(float(np.nanmedian(kp_err)), 1) if finite.any() else None,
        "keypoint_p90_px": round(float(np.nanpercentile(kp_err, 90)), 1) if finite.any() else None,
        "keypoint_median_px_per_camera": {
            n: (round(float(np.nanmedian(kp_err[:, c])), 1) if finite[:, c].any() else None)
            for c, n in enumerate(names)
        },
        "keypoint_median_px_per_landmark": {
            n: (round(float(np.nanmedian(kp_err[:, :, i])), 1) if finite[:, :, i].any() else None)
            for i, n in enumerate(landmark_names)
        },
        "frames_left": int(left.sum()),
        "frames_left_list": [int(f) for f in frames[left]],
        "joints_left": sorted({str(j) for j in worst_joint[left]}),
        "seconds_per_frame": (round(float(np.mean(per_frame_s)), 2) if per_frame_s else None),
        "reinitialised_frames": reinit,
        "per_frame": {
            "frame": [int(f) for f in frames],
            "iou": np.round(iou, 3).tolist(),
            "keypoint_median_px": [
                round(float(np.nanmedian(e)), 1) if np.isfinite(e).any() else None for e in kp_err
            ],
            "min_views_inside": views_in.min(axis=1).tolist(),
            "worst_joint": [str(j) for j in worst_joint],
        },
    }


def triangulated_landmarks(session, frames: np.ndarray, keypoints) -> dict:
    """The keypoint error of no body at all: each frame's landmarks triangulated by RANSAC over views
    (:func:`~pipeline.observe.landmark_model.triangulate_ransac`, as Pose2Sim and FreeMoCap do) and
    reprojected, the same landmarks and visibility as :func:`measure_run` (a floor set by the
    detector's disagreement between views and the calibration, not a bound: a body model may land
    nearer some landmarks than their triangulation's outliers do)."""
    from pipeline.observe.landmark_model import MODEL_INDICES, reproject, triangulate_ransac

    err = np.full((len(frames), session.n_cameras, len(MODEL_INDICES)), np.nan)
    for k, f in enumerate(frames):
        xy, vis = keypoints.frame(int(f))
        points = triangulate_ransac(session.cameras, xy, vis)[0][MODEL_INDICES]
        e = np.linalg.norm(reproject(session.cameras, points) - xy[:, MODEL_INDICES], axis=-1)
        e[vis[:, MODEL_INDICES] <= KEYPOINT_VISIBILITY] = np.nan
        err[k] = e
    ok = np.isfinite(err).any()
    return {
        "label": "triangulated",
        "keypoint_median_px": round(float(np.nanmedian(err)), 1) if ok else None,
        "keypoint_p90_px": round(float(np.nanpercentile(err, 90)), 1) if ok else None,
        "keypoint_median_px_per_camera": {
            n: (round(float(np.nanmedian(err[:, c])), 1) if np.isfinite(err[:, c]).any() else None)
            for c, n in enumerate(session.names)
        },
    }


# ------------------------------------------------------------------------------------ the sheet


def _crop_box(boxes: list[tuple[int, int, int, int]], size: tuple[int, int], pad: float = 0.06):
    """The union of ``(x0, y0, x1, y1)`` boxes, padded by ``pad`` of its size, inside the image."""
    b = np.array(boxes, dtype=np.float64)
    x0, y0, x1, y1 = b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()
    px, py = pad * (x1 - x0), pad * (y1 - y0)
    w, h = size
    return (int(max(0, x0 - px)), int(max(0, y0 - py)), int(min(w, x1 + px)), int(min(h, y1 + py)))


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    ys, xs = np.nonzero(mask)
    return (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1) if len(xs) else None


def contact_sheet(runs: list[Run], session, frames: list[int], tile_height: int = 240,
                  render_side: int = 640) -> np.ndarray:  # fmt: skip
    """(H, W, 3) uint8 RGB: rows ``frames``, column groups cameras, the runs side by side in a group."""
    import cv2

    from pipeline.observe.observations import tracking_size
    from pipeline.track.overlay import model_silhouettes

    cams = session.cameras
    size = tracking_size(max((tuple(c.size) for c in cams), key=lambda s: s[0] * s[1]), render_side)
    small = [c.resized(size) for c in cams]
    # model silhouettes at render_side, contours scaled to each camera's full resolution
    contours: dict[tuple[int, int, int], list[np.ndarray]] = {}
    boxes: list[list[tuple[int, int, int, int]]] = [[] for _ in cams]
    masks = {f: _full_masks(session, f) for f in frames}
    for r, run in enumerate(runs):
        for f in frames:
            verts = run.body.pose_vertices(run.pose(f)[None])[0]
            model = model_silhouettes(verts, run.body.mesh.faces, small)
            for c, cam in enumerate(cams):
                scale = np.array([cam.size[0] / size[0], cam.size[1] / size[1]])
                cs, _ = cv2.findContours(model[c].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
                contours[r, f, c] = [np.round((p + 0.5) * scale - 0.5).astype(np.int32) for p in cs]
                b = _box(model[c])
                if b is not None:
                    boxes[c].append(tuple(int(v) for v in np.array(b) * np.tile(scale, 2)))
    for f in frames:
        for c in range(len(cams)):
            b = _box(masks[f][c])
            if b is not None:
                boxes[c].append(b)
    crops = [_crop_box(boxes[c] or [(0, 0, *cam.size)], cam.size) for c, cam in enumerate(cams)]
    rows = []
    gap = 6
    for f in frames:
        tiles = []
        for c in range(len(cams)):
            image = np.ascontiguousarray(session.frame(c, f))
            ms, _ = cv2.findContours(masks[f][c].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            x0, y0, x1, y1 = crops[c]
            width = max(1, round(tile_height * (x1 - x0) / max(y1 - y0, 1)))
            crop = cv2.resize(image[y0:y1, x0:x1], (width, tile_height), interpolation=cv2.INTER_AREA)
            scale = np.array([width / max(x1 - x0, 1), tile_height / max(y1 - y0, 1)])

            def to_tile(cs: list[np.ndarray], x0=x0, y0=y0, scale=scale) -> list[np.ndarray]:
                return [np.round((p - [x0, y0]) * scale).astype(np.int32) for p in cs]

            group = []
            for r in range(len(runs)):
                tile = crop.copy()  # contours drawn at the tile's scale: one pixel wide
                cv2.drawContours(tile, to_tile(ms), -1, (255, 60, 60), 1, cv2.LINE_AA)
                cv2.drawContours(tile, to_tile(contours[r, f, c]), -1, (40, 255, 40), 1, cv2.LINE_AA)
                label = f"{runs[r].label} f{f}" if c == 0 else runs[r].label
                cv2.putText(
                    tile, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
                )
                group.append(tile)
                group.append(np.full((tile_height, 1, 3), 255, np.uint8))
            tiles.append(np.concatenate(group[:-1], axis=1))
            tiles.append(np.full((tile_height, gap, 3), 255, np.uint8))
        rows.append(np.concatenate(tiles[:-1], axis=1))
        rows.append(np.full((gap // 2, rows[-1].shape[1], 3), 255, np.uint8))
    body = np.concatenate(rows[:-1], axis=0)
    # a header naming the camera groups
    header = np.full((22, body.shape[1], 3), 255, np.uint8)
    x = 0
    for c, cam in enumerate(cams):
        x0, y0, x1, y1 = crops[c]
        width = max(1, round(tile_height * (x1 - x0) / max(y1 - y0, 1)))
        cv2.putText(header, cam.name, (x + 4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        x += len(runs) * (width + 1) - 1 + gap
    return np.concatenate([header, body], axis=0)


def write_jpeg(path: Path, rgb: np.ndarray, quality: int = 80) -> None:
    """Write an RGB image as JPEG atomically."""
    import cv2

    from pipeline.core.atomic import atomic_write

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise OSError(f"could not encode {path}")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.tobytes())


# ------------------------------------------------------------------------------------ the command


def _table(records: list[dict]) -> str:
    names = list(records[0]["iou_per_camera"])
    iou = "IoU " + " / ".join(names)
    head = f"{'run':<10} {iou:<44} {'mean':>5} {'kp px med (p90)':>16} {'left':>5} {'s/frame':>8}"
    lines = [head]
    for r in records:
        per = " / ".join(f"{r['iou_per_camera'][n]:.2f}" for n in names)
        kp = (
            "-"
            if r["keypoint_median_px"] is None
            else f"{r['keypoint_median_px']:.1f} ({r['keypoint_p90_px']:.0f})"
        )
        spf = "-" if r["seconds_per_frame"] is None else f"{r['seconds_per_frame']:.1f}"
        lines.append(
            f"{r['label']:<10} {per:<44} {r['iou_mean']:5.2f} {kp:>16} {r['frames_left']:5d} {spf:>8}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> dict:
    from pipeline.core.errors import InputError
    from pipeline.observe.keypoints import load_session_keypoints
    from pipeline.track.run import open_session

    if args.resolution < 16 or args.step < 1 or args.tile < 32 or not 0 <= args.dilate < 0.5:
        raise InputError(
            "--resolution >= 16, --step >= 1, --tile >= 32, --dilate in [0, 0.5)", field="options"
        )
    if not 1 <= args.quality <= 100:
        raise InputError(f"must be in [1, 100], got {args.quality}", field="--quality")
    session = open_session(args.session, calibration=args.calibration)
    if not 1 <= args.min_views <= session.n_cameras:
        raise InputError(f"must be in [1, {session.n_cameras}]", field="--min-views")
    for c, name in enumerate(session.names):
        if not session.has_masks(c):
            raise InputError(f"camera {name} has no masks: run `mocap segment SESSION` first",
                             path=Path(args.session) / "masks" / name)  # fmt: skip
    keypoints = load_session_keypoints(session.root, session.cameras, session.n_frames)
    if keypoints is None:
        raise InputError(
            "no keypoints: run `mocap segment SESSION` first", path=Path(args.session) / "keypoints"
        )
    runs = [Run(label, Path(subject), Path(out)) for label, subject, out in args.run]
    common = sorted(set.intersection(*(set(r.frames.tolist()) for r in runs)))
    if not common:
        raise InputError("the runs have no tracked frame in common", field="--run")
    frames = np.array(common, dtype=np.int64)
    for c in range(session.n_cameras):
        session.check_masks(c, frames)
    records = []
    for r in runs:
        log.info("measuring %s (%d frames)", r.label, len(frames))
        records.append(measure_run(r, session, frames, keypoints, resolution=args.resolution,
                                   dilate=args.dilate, min_views=args.min_views))  # fmt: skip
    floor = triangulated_landmarks(session, frames, keypoints)
    print(_table(records))
    print(f"{'(landmarks triangulated per frame, no body)':<61} {floor['keypoint_median_px']:>5.1f} "
          f"({floor['keypoint_p90_px']:.0f})")  # fmt: skip
    result = {
        "session": str(args.session),
        "frames": [int(frames[0]), int(frames[-1]) + 1],
        "resolution": args.resolution,
        "dilate": args.dilate,
        "min_views": args.min_views,
        "targets": TARGETS,
        "runs": records,
        "triangulated": floor,
    }
    if args.sheet is not None:
        shown = [int(f) for f in frames if f % args.step == 0] or [int(frames[0])]
        write_jpeg(args.sheet, contact_sheet(runs, session, shown, tile_height=args.tile), args.quality)
        result["sheet"] = {"path": str(args.sheet), "frames": shown}
        print(f"contact sheet -> {args.sheet} (frames {shown[0]}..{shown[-1]} every {args.step})")
    return result
