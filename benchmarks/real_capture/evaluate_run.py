#!/usr/bin/env python
# Usage: see docs/real_capture.md (run with PYTHONPATH at the checkout).
"""IoU per camera of the tracked model against the MediaPipe masks (SESSION/masks), and the median
distance of the model's landmark points to the detected landmarks (full-resolution px), per run."""

import json
import sys

import cv2
import numpy as np

from pipeline.body.loader import load_body
from pipeline.observe.keypoints import load_session_keypoints
from pipeline.observe.landmark_model import MODEL_INDICES, load_offsets, model_points
from pipeline.observe.observations import tracking_size
from pipeline.observe.segment import mask_path
from pipeline.render.scene import Projector
from pipeline.track.overlay import model_silhouettes
from pipeline.track.run import open_session

session = open_session(sys.argv[1])
subject = sys.argv[2]
out = sys.argv[3]
body = load_body(subject)
z = np.load(f"{out}/pose.npz")
frames, poses = z["frames"], z["poses"]
kp = load_session_keypoints(session.root, session.cameras, session.n_frames)
size = tracking_size(max((tuple(c.size) for c in session.cameras), key=lambda s: s[0] * s[1]), 320)
cams = [c.resized(size) for c in session.cameras]
off = load_offsets(subject, body.skeleton)

verts = body.pose_vertices(poses)
ious, errs, inside = [], [], []
proj = Projector(session.cameras)
for k, f in enumerate(frames):
    model = model_silhouettes(verts[k], body.mesh.faces, cams)
    row = []
    for c, cam in enumerate(session.cameras):
        p = mask_path(session.root, cam.name, int(f))
        if not p.is_file():
            row.append(np.nan)
            continue
        m = cv2.resize(cv2.imread(str(p), 0), size, interpolation=cv2.INTER_AREA) > 127
        row.append((model[c] & m).sum() / max((model[c] | m).sum(), 1))
    ious.append(row)
    pts = model_points(poses[k : k + 1], body.skeleton, off)
    px = proj(pts)[0, :, :, :2]  # (C, L, 2)
    xy, vis = kp.frame(int(f))
    e = np.linalg.norm(px - xy[:, MODEL_INDICES], axis=-1)
    e[vis[:, MODEL_INDICES] < 0.5] = np.nan
    errs.append(e)
ious = np.array(ious)
errs = np.array(errs)
res = {
    "frames": len(frames),
    "iou_per_camera": dict(zip(session.names, np.nanmean(ious, 0).round(3).tolist(), strict=False)),
    "iou_mean": round(float(np.nanmean(ious)), 3),
    "keypoint_median_px": round(float(np.nanmedian(errs)), 1),
    "keypoint_p90_px": round(float(np.nanpercentile(errs, 90)), 1),
}
rep = json.load(open(f"{out}/report.json"))
res["seconds_per_frame"] = round(rep["totals"]["seconds_per_frame"], 2)
res["reinitialised"] = rep.get("keypoints", {}).get("reinitialised_frames")
print(json.dumps(res))
