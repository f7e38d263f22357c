"""Search error or energy bias? The init's joint shape energy at the true body and poses against its own.

    PYTHONPATH=TREE python benchmarks/init/energy_at_truth.py SESSION SUBJECT [--profile -0.04,0,0.04]
        [--pose-evals 3000]

For the shape frames of a ``mocap init`` SUBJECT (``SUBJECT/init/summary.json``) of a synthetic
SESSION (``gt/subject.json``, ``gt/poses.npz``, ``gt/masks``): the joint XOR (the init's energy,
:class:`pipeline.track.shape_fit.JointShapeEnergy`, 240 px, the silhouettes the init fits:
:class:`pipeline.track.shape_fit.SharpSilhouettes`) of the true body in the true poses and of the
fitted body in the fitted poses, each against the observed silhouettes and against the true masks;
per frame, the largest differences of the fitted poses from the true ones; with ``--profile``, the
joint XOR of the true body made ``dh`` metres taller, every frame's pose refitted in small ranges from
the true one (the energy's own minimum along the height). The true body is the subject's feature
vector after :func:`pipeline.body.subject.make_subject`'s corrections, through the init's own
:meth:`pipeline.track.init.MakeHumanShape.make`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from pipeline.body import shape_space as ss
from pipeline.body import subject as subj
from pipeline.body.limits import load_joint_limits
from pipeline.observe.likelihood import make_likelihood
from pipeline.observe.observations import FrameObservations, ObservationConfig, Observer
from pipeline.optimise import Bounds
from pipeline.render.scene import Scene
from pipeline.track.init import MakeHumanShape, whole_pose
from pipeline.track.run import open_session
from pipeline.track.shape_fit import JointShapeEnergy, SharpSilhouettes


def true_features(space, requested: dict) -> np.ndarray:
    """The feature vector ``make_subject`` ends with for ``requested`` (its measured corrections)."""
    target = space.feature_vector(requested)
    f = target.copy()
    iters = [ss.FEATURES.index(k) for k in subj.ITERATED]
    _, meas = subj.body_from_weights(space, space.weights_from_features(f))
    for _ in range(6):
        resid = np.array([target[i] - meas[ss.FEATURES[i]] for i in iters])
        if abs(resid[0]) < 5e-4 and abs(resid[1]) < 0.05 and abs(resid[2]) < 1e-3:
            break
        f[iters] += resid
        _, meas = subj.body_from_weights(space, space.weights_from_features(f))
    return f[:5]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("subject", type=Path)
    ap.add_argument("--profile", default="", help="comma-separated height changes dh (metres)")
    ap.add_argument("--pose-evals", type=int, default=3000)
    args = ap.parse_args()
    summary = json.loads((args.subject / "init" / "summary.json").read_text())
    fit = summary["shape_fit"]
    frames = fit["frames"]
    shape = MakeHumanShape()
    truth = json.loads((args.session / "gt" / "subject.json").read_text())
    f_true = true_features(shape.space, truth["features"]["requested"])
    f_fit = np.array([summary["features"][n] for n in shape.names])
    gt = np.load(args.session / "gt" / "poses.npz")
    gt_poses = gt["poses"][frames]
    fit_poses = np.array([r["pose"] for r in fit["per_frame"]])
    session = open_session(args.session)
    observer = Observer(session, ObservationConfig(long_side=240, silhouettes="auto"))
    sharp = SharpSilhouettes(observer)
    cams = observer.cameras
    observed = [sharp.observe(f) for f in frames]
    masks = []
    for f in frames:
        views = []
        for cam in session.cameras:
            m = cv2.imread(
                str(args.session / "gt" / "masks" / cam.name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE
            )
            views.append(
                cv2.resize((m > 127).astype(np.float32), observer.size, interpolation=cv2.INTER_AREA) > 0.5
            )
        masks.append(FrameObservations(np.stack(views), None, None))

    def liks(body, obs_list):
        out = []
        for o in obs_list:
            lik = make_likelihood("xor", o, Scene(body.pose_vertices, cams, body.mesh.faces,
                                                  cull_backfaces=body.mesh.is_closed))  # fmt: skip
            lik.set_layer(7)
            out.append(lik)
        return out

    def joint(feats, poses, obs_list):
        body = shape.make(feats)
        e = JointShapeEnergy(shape, liks(body, obs_list), cams, poses, body.skeleton.dof_index("root_tz"))
        return float(e(e.x0(feats)[None])[0]), e.per_frame[0]

    print(f"{args.session.name}: frames {frames}, true height {truth['measured_height_m']:.3f} m, "
          f"fitted {summary['standing_height_m']:.3f} m")  # fmt: skip
    print(f"  features true {np.round(f_true, 3)}, fitted {np.round(f_fit, 3)} ({', '.join(shape.names)})")

    def share(a, b):
        return np.logical_xor(a, b).sum() / max(np.logical_or(a, b).sum(), 1)

    xor = [
        np.mean([share(a, b) for a, b in zip(o.masks, t.masks, strict=True)])
        for o, t in zip(observed, masks, strict=True)
    ]
    print(f"  observed silhouettes against the true masks, XOR / union per frame: {np.round(xor, 3)}")
    for name, feats, poses in (("true", f_true, gt_poses), ("fitted", f_fit, fit_poses)):
        for oname, obs_list in (("observed", observed), ("true masks", masks)):
            e, per = joint(feats, poses, obs_list)
            print(f"  {name} body and poses | {oname}: joint XOR {e:.4f}, per frame {np.round(per, 4)}")
    names = list(gt["dof_names"])
    for k, f in enumerate(frames):
        d = fit_poses[k] - gt_poses[k]
        d[3:] = np.degrees((d[3:] + np.pi) % (2 * np.pi) - np.pi)
        d[:3] *= 100.0
        top = np.argsort(-np.abs(d))[:4]
        print(
            f"  frame {f}: fitted - true "
            + ", ".join(f"{names[i]} {d[i]:+.0f}{' cm' if i < 3 else ' deg'}" for i in top)
        )
    rng = np.random.default_rng(0)
    h = shape.names.index("height")
    hips = shape.make(f_true).skeleton.rest_positions[0, 2]
    for dh in [float(x) for x in args.profile.split(",") if x.strip()]:
        feats = f_true.copy()
        feats[h] += dh
        body = shape.make(feats)
        lim = load_joint_limits(body.skeleton)
        start = gt_poses.copy()
        start[:, body.skeleton.dof_index("root_tz")] -= body.skeleton.rest_positions[0, 2] - hips
        es = [whole_pose(lik, start[k], Bounds(lim.lower, lim.upper), body.skeleton, evals=args.pose_evals,
                         restarts=1, sigma=0.1, popsize=60, rng=rng, sigma_root=0.01)[1]
              for k, lik in enumerate(liks(body, observed))]  # fmt: skip
        print(f"  true body {dh * 100:+.1f} cm ({shape.standing_height(body, feats):.3f} m), poses refitted "
              f"from the true ones: joint XOR {np.mean(es):.4f}, per frame {np.round(es, 4)}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
