"""Compare CMU 01.asf + 01_01.amc with the third-party BVH conversion 01_01.bvh (same trial).

    .venv/bin/python scripts/compare_asf_bvh.py [--data ../shared/data/cmu] [--json PATH]

Both are read by our readers, put through our FK into the DESIGN.md world (metres, Z up), matched
frame by frame (the BVH has an extra T-pose frame 0, dropped) and joint by joint (BVH joint = head of
the ASF bone of the same place, table ``BVH_TO_ASF``). Units: the cgspeed BVH is in the ASF's own
length unit (its root translations equal the AMC's), so both use the ASF's metres per unit.

Reported: per-joint mean / max distance (mm) as read; the same after a per-frame similarity fit
(rotation, translation, scale; Umeyama 1991); and after giving the ASF the BVH's hierarchy (the BVH
attaches Neck, LeftShoulder, RightShoulder at the head of Spine1 = thorax and the finger/thumb joints
at the head of LeftHand/RightHand = wrist, dropping the thorax and wrist segments), which isolates
what is left: the rounding of the BVH's channels to 4 decimals.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline.io.asf_amc import read_amc  # noqa: E402
from pipeline.io.bvh import read_bvh  # noqa: E402
from pipeline.io.motion import Motion  # noqa: E402
from pipeline.io.motion_fk import motion_positions  # noqa: E402

BVH_TO_ASF = {
    "Hips": "root",
    "LHipJoint": "lhipjoint",
    "LeftUpLeg": "lfemur",
    "LeftLeg": "ltibia",
    "LeftFoot": "lfoot",
    "LeftToeBase": "ltoes",
    "RHipJoint": "rhipjoint",
    "RightUpLeg": "rfemur",
    "RightLeg": "rtibia",
    "RightFoot": "rfoot",
    "RightToeBase": "rtoes",
    "LowerBack": "lowerback",
    "Spine": "upperback",
    "Spine1": "thorax",
    "Neck": "lowerneck",
    "Neck1": "upperneck",
    "Head": "head",
    "LeftShoulder": "lclavicle",
    "LeftArm": "lhumerus",
    "LeftForeArm": "lradius",
    "LeftHand": "lwrist",
    "LeftFingerBase": "lhand",
    "LFingers": "lfingers",
    "LThumb": "lthumb",
    "RightShoulder": "rclavicle",
    "RightArm": "rhumerus",
    "RightForeArm": "rradius",
    "RightHand": "rwrist",
    "RightFingerBase": "rhand",
    "RFingers": "rfingers",
    "RThumb": "rthumb",
}
# ASF bones whose segment the BVH drops: their children start at the bone's head in the BVH
DROPPED_SEGMENTS = ("thorax", "lwrist", "rwrist")


def similarity_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Best similarity transform of ``src`` onto ``dst`` per frame (Umeyama 1991), applied to ``src``.

    Parameters
    ----------
    src, dst : (F, J, 3) float64.

    Returns
    -------
    (F, J, 3) float64: ``s R src + t`` minimising the squared distance to ``dst`` in each frame.
    """
    mu_s, mu_d = src.mean(1, keepdims=True), dst.mean(1, keepdims=True)
    a, b = src - mu_s, dst - mu_d
    cov = np.einsum("fji,fjk->fik", b, a) / src.shape[1]
    u, sig, vt = np.linalg.svd(cov)
    d = np.ones((src.shape[0], 3))
    d[:, 2] = np.sign(np.linalg.det(u @ vt))
    rot = u @ (d[:, :, None] * vt)
    var = (a**2).sum((1, 2)) / src.shape[1]
    s = (sig * d).sum(1) / var
    return s[:, None, None] * np.einsum("fik,fjk->fji", rot, a) + mu_d


def with_bvh_hierarchy(motion: Motion) -> Motion:
    """The ASF motion with the children of ``DROPPED_SEGMENTS`` moved to the head of that bone."""
    skel = motion.skeleton
    joints = []
    for j in skel.joints:
        if j.parent >= 0 and skel.joints[j.parent].name in DROPPED_SEGMENTS:
            j = j.replace(offset=np.zeros(3))
        joints.append(j)
    return Motion(skel.replace(joints=tuple(joints)), motion.values, motion.frame_time)


def compare(data: Path) -> dict:
    """Run the comparison; returns per-joint and overall figures in millimetres."""
    amc = read_amc(data / "01_01.amc", data / "01.asf")
    bvh = read_bvh(data / "01_01.bvh", units=amc.skeleton.scale)
    if bvh.num_frames != amc.num_frames + 1:
        raise ValueError(
            f"expected the BVH to have one frame more than the AMC, got {bvh.num_frames} vs {amc.num_frames}"
        )
    names = bvh.skeleton.names
    idx = [amc.skeleton.index(BVH_TO_ASF[n]) for n in names]
    pb = motion_positions(bvh)[1:]  # drop the T-pose frame 0
    pa = motion_positions(amc)[:, idx]
    pa_h = motion_positions(with_bvh_hierarchy(amc))[:, idx]
    d_raw = np.linalg.norm(pa - pb, axis=-1) * 1000.0
    d_fit = np.linalg.norm(similarity_fit(pa, pb) - pb, axis=-1) * 1000.0
    d_h = np.linalg.norm(pa_h - pb, axis=-1) * 1000.0
    per_joint = {
        n: {
            "asf_bone": BVH_TO_ASF[n],
            "mean_mm": float(d_raw[:, k].mean()),
            "max_mm": float(d_raw[:, k].max()),
            "fit_mean_mm": float(d_fit[:, k].mean()),
            "same_hierarchy_max_mm": float(d_h[:, k].max()),
        }
        for k, n in enumerate(names)
    }
    return {
        "frames": int(pa.shape[0]),
        "joints": len(names),
        "metres_per_unit": amc.skeleton.scale,
        "mean_mm": float(d_raw.mean()),
        "max_mm": float(d_raw.max()),
        "similarity_fit_mean_mm": float(d_fit.mean()),
        "similarity_fit_max_mm": float(d_fit.max()),
        "same_hierarchy_mean_mm": float(d_h.mean()),
        "same_hierarchy_max_mm": float(d_h.max()),
        "dropped_segments_mm": {
            b: float(
                np.linalg.norm(amc.skeleton.joints[amc.skeleton.index(b)].end_site)
                * amc.skeleton.scale
                * 1000.0
            )
            for b in DROPPED_SEGMENTS
        },
        "per_joint": per_joint,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "cmu")
    parser.add_argument("--json", type=Path, help="write the figures as JSON")
    args = parser.parse_args(argv)
    r = compare(args.data)
    print(f"{r['frames']} frames, {r['joints']} joints, {r['metres_per_unit']:.6f} m per unit")
    print(
        f"{'BVH joint':16s} {'ASF bone':10s} {'mean mm':>8s} {'max mm':>8s} {'fit mm':>8s} "
        f"{'same-h max':>10s}"
    )
    for n, v in r["per_joint"].items():
        print(
            f"{n:16s} {v['asf_bone']:10s} {v['mean_mm']:8.2f} {v['max_mm']:8.2f} {v['fit_mean_mm']:8.2f} "
            f"{v['same_hierarchy_max_mm']:10.4f}"
        )
    print(f"as read:                mean {r['mean_mm']:.2f} mm, max {r['max_mm']:.2f} mm")
    print(
        f"per-frame similarity:   mean {r['similarity_fit_mean_mm']:.2f} mm, "
        f"max {r['similarity_fit_max_mm']:.2f} mm"
    )
    print(
        f"BVH's hierarchy on ASF: mean {r['same_hierarchy_mean_mm']:.4f} mm, "
        f"max {r['same_hierarchy_max_mm']:.4f} mm"
    )
    print(
        "segments the BVH drops: " + ", ".join(f"{k} {v:.1f} mm" for k, v in r["dropped_segments_mm"].items())
    )
    if args.json:
        from pipeline.core.atomic import atomic_write

        with atomic_write(args.json) as fh:
            json.dump(r, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
