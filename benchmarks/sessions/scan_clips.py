"""Scan the CMU clips for the stretches of the widened benchmark set (``mocap bench sessions --widened``).

Every clip is prepared as a benchmark session prepares it (leading T-pose frame dropped, resampled
to 30 fps, so a frame number here is a session's ``start``) and retargeted onto the default 1.75 m
skeleton (bone directions are kept, so the measures below do not depend on the subject). Per frame:

- ``pelvis``: pelvis height over the lower foot joint, as a fraction of the same at rest (1 standing,
  < 0.8 crouched);
- ``knee``: knee flexion, degrees, the smaller of the two knees (0 straight);
- ``wrist``: the higher wrist's height over the top of the head, metres (> 0: a hand above the head);
- ``elev``: the higher upper arm's elevation from hanging down, degrees (90 horizontal, 180 straight up);
- ``yaw``: the hip line's heading, degrees, unwrapped;
- ``air``: the lower foot's height over its median height, metres (a jump's flight).

Printed: the clip every ``--every`` frames, then where things happen (crouches, raised arms,
flights, turns: :func:`events`) and the stretches found (:func:`stretches`: the deepest crouch, the
highest hands, the fastest half-turn, i.e. the 30-frame window with the largest heading change, the
highest jump). Run from the repository root::

    PYTHONPATH=$PWD python benchmarks/sessions/scan_clips.py [--data DIR] [--every 5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import capsule_subject
from pipeline.commands.synth import load_motion
from pipeline.synth.retarget import retarget
from pipeline.synth.session import SynthConfig, clip_frames

CLIPS = ("01_01.bvh", "131_01_3dsmax_naming.bvh", "12_01.bvh")
FPS = 30.0
WINDOW = 30  # frames of the widened set's Cycles sessions


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def measures(joints: np.ndarray, names: tuple[str, ...], rest: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame measures (module docstring) of joint positions ``joints`` (F, J, 3) of our skeleton."""
    j = {n: i for i, n in enumerate(names)}
    feet = joints[:, [j["LeftFoot"], j["RightFoot"]], 2]
    standing = rest[j["Hips"], 2] - rest[[j["LeftFoot"], j["RightFoot"]], 2].min()
    pelvis = (joints[:, j["Hips"], 2] - feet.min(axis=1)) / standing
    knees = []
    for side in ("Left", "Right"):
        hip, knee, ankle = (joints[:, j[side + n]] for n in ("UpLeg", "Leg", "Foot"))
        knees.append(_angle(knee - hip, ankle - knee))
    wrist = np.maximum(joints[:, j["LeftHand"], 2], joints[:, j["RightHand"], 2]) - joints[:, j["HeadEnd"], 2]
    down = np.array([0.0, 0.0, -1.0])
    elev = np.maximum(
        *(_angle(joints[:, j[s + "ForeArm"]] - joints[:, j[s + "Arm"]], down) for s in ("Left", "Right"))
    )
    hipline = joints[:, j["LeftUpLeg"]] - joints[:, j["RightUpLeg"]]
    yaw = np.degrees(np.unwrap(np.arctan2(hipline[:, 1], hipline[:, 0])))
    low = feet.min(axis=1)
    return {
        "pelvis": pelvis,
        "knee": np.minimum(*knees),
        "wrist": wrist,
        "elev": elev,
        "yaw": yaw,
        "air": low - np.median(low),
    }


def scan(path: Path) -> tuple[int, dict[str, np.ndarray]]:
    """(frames at 30 fps, per-frame measures) of one clip."""
    motion = load_motion(path)
    clip = clip_frames(motion, SynthConfig(frames=None, fps=FPS))
    body = capsule_subject()
    poses = retarget(clip, body.skeleton, load_joint_limits(body.skeleton))
    joints = joint_positions(poses, body.skeleton)
    return clip.num_frames, measures(joints, body.skeleton.joint_names, body.skeleton.rest_positions)


def stretches(n: int, m: dict[str, np.ndarray], window: int = WINDOW) -> dict[str, dict]:
    """The stretches the widened set takes from a clip: one frame or window per rule."""
    out = {}
    f = int(np.argmin(m["pelvis"]))
    out["deepest_crouch"] = {"frame": f, "pelvis": float(m["pelvis"][f]), "knee": float(m["knee"][f])}
    f = int(np.argmax(m["wrist"]))
    out["highest_hands"] = {
        "frame": f,
        "wrist_over_head_m": float(m["wrist"][f]),
        "elev": float(m["elev"][f]),
    }
    turn = np.abs(m["yaw"][window:] - m["yaw"][:-window])
    f = int(np.argmax(turn))
    out["fastest_turn"] = {"frame": f, "window": window, "degrees": float(turn[f])}
    f = int(np.argmax(m["air"]))
    out["highest_jump"] = {"frame": f, "air_m": float(m["air"][f])}
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] frames of every run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def events(m: dict[str, np.ndarray], window: int = WINDOW) -> dict[str, list]:
    """Where things happen: crouches (pelvis < 0.8; frame and depth of the lowest), raised arms
    (elevation > 100 deg), flights (the lower foot > 0.1 m up; frame and height of the highest),
    turns (heading changing by > 90 deg over ``window`` frames: the frames where such a window starts)."""
    out: dict[str, list] = {}
    for name, mask, key, pick in (
        ("crouches", m["pelvis"] < 0.8, "pelvis", np.argmin),
        ("arms_raised", m["elev"] > 100.0, "elev", np.argmax),
        ("flights", m["air"] > 0.1, "air", np.argmax),
    ):
        out[name] = []
        for a, b in _runs(mask):
            f = a + int(pick(m[key][a : b + 1]))
            out[name].append({"frames": [a, b], "peak": f, key: round(float(m[key][f]), 2)})
    turn = np.abs(m["yaw"][window:] - m["yaw"][:-window]) > 90.0
    out["turns"] = [{"starts": [a, b], "window": window} for a, b in _runs(turn)]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--data", type=Path, default=Path(__file__).resolve().parents[3] / "shared" / "data" / "cmu"
    )
    parser.add_argument("--every", type=int, default=5, help="print every N-th frame (default 5)")
    parser.add_argument("--json", type=Path, default=None, help="write the per-frame measures here")
    args = parser.parse_args()
    record = {}
    for name in CLIPS:
        n, m = scan(args.data / name)
        print(f"{name}: {n} frames at {FPS:g} fps")
        print(f"  {'frame':>5} {'pelvis':>6} {'knee':>5} {'wrist':>6} {'elev':>5} {'yaw':>7} {'air':>5}")
        for f in range(0, n, args.every):
            print(
                f"  {f:5d} {m['pelvis'][f]:6.2f} {m['knee'][f]:5.0f} {m['wrist'][f]:+6.2f} "
                f"{m['elev'][f]:5.0f} {m['yaw'][f]:7.0f} {m['air'][f]:5.2f}"
            )
        found = stretches(n, m)
        happens = events(m)
        for kind, items in happens.items():
            print(f"  {kind}: " + "; ".join(" ".join(f"{k} {v}" for k, v in it.items()) for it in items))
        for rule, what in found.items():
            print(
                f"  {rule}: "
                + ", ".join(f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in what.items())
            )
        record[name] = {
            "frames": n,
            "stretches": found,
            "events": happens,
            **{k: np.round(v, 4).tolist() for k, v in m.items()},
        }
    if args.json is not None:
        args.json.write_text(json.dumps(record, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
