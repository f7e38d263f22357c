"""The first-frame pose (stages 1-5 of ``pipeline.track.init``) on the TRUE body, per limb, against the truth.

    PYTHONPATH=TREE python benchmarks/init/limb_starts.py --json OUT.json [--frame F] [--starts 0 2] \
        [--seed S] SESSION [SESSION ...]

For every SESSION and every ``--starts`` value (``InitConfig.limb_starts``; 0 = the rest start alone,
the code before the multi-start) runs :func:`pipeline.track.init.fit_pose` on frame F with the
session's true body (``SESSION/gt/subject``), the background-subtracted silhouettes at the init's
resolution and its defaults, and records per joint the distance to the true joint
(``SESSION/gt/poses.npz``) after stage 4 (the hierarchy) and after stage 5 (the whole pose), the
energy evaluations (poses put through ``Scene.screen``) and the CPU seconds (``time.process_time``).
The true body isolates the pose search from the shape fit: the figures are the search's own.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

LIMBS = {  # the joint at the end of each segment
    "head": "Head",
    "l_upper_arm": "LeftForeArm", "l_forearm": "LeftHand", "l_hand": "LeftHandEnd",
    "r_upper_arm": "RightForeArm", "r_forearm": "RightHand", "r_hand": "RightHandEnd",
    "l_thigh": "LeftLeg", "l_calf": "LeftFoot", "l_toe": "LeftToeEnd",
    "r_thigh": "RightLeg", "r_calf": "RightFoot", "r_toe": "RightToeEnd",
}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+", type=Path)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--starts", type=int, nargs="+", default=[0, 2])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)

    from pipeline.body.kinematics import joint_positions
    from pipeline.body.loader import load_body
    from pipeline.observe.observations import ObservationConfig, Observer
    from pipeline.render.scene import Scene
    from pipeline.track.init import InitConfig, _turned_around, fit_pose
    from pipeline.track.run import open_session
    from pipeline.track.shape_fit import SharpSilhouettes

    count = [0]
    screen = Scene.screen

    def counted(self, poses):
        count[0] += len(np.atleast_2d(poses))
        return screen(self, poses)

    Scene.screen = counted
    records = json.loads(args.json.read_text()) if args.json.is_file() else []
    for path in args.sessions:
        body = load_body(path / "gt" / "subject")
        gt = np.load(path / "gt" / "poses.npz")
        true = gt["poses"][list(gt["frames"]).index(args.frame)]
        names = list(body.skeleton.joint_names)
        true_j = joint_positions(true[None], body.skeleton)[0]
        for k in args.starts:
            config = InitConfig(silhouettes="background", limb_starts=k, seed=args.seed)
            cfg = ObservationConfig(long_side=config.long_side, silhouettes=config.silhouettes)
            observer = Observer(open_session(path), cfg)
            count[0] = 0
            t0 = time.process_time()
            rng = np.random.default_rng(args.seed)
            obs = SharpSilhouettes(observer).observe(args.frame)
            fp = fit_pose(observer, args.frame, body, config, rng, obs=obs)
            stage = dict((n, p) for n, _, p in fp.stages)
            fitted = fp.pose
            fp = _turned_around(fp, body, observer.cameras, config, rng)
            cpu = time.process_time() - t0
            rec = {"session": path.name, "frame": args.frame, "limb_starts": k, "seed": args.seed,
                   "evaluations": count[0], "cpu_s": round(cpu, 1), "energy": fp.energy,
                   "turned_around": fp.stages[-1][0] == "turned_around"}  # fmt: skip
            for label, pose in (("stage4", stage["forearms_calves"]), ("stage5", fitted), ("final", fp.pose)):
                err = np.linalg.norm(joint_positions(pose[None], body.skeleton)[0] - true_j, axis=1) * 1000
                rec[label] = {limb: round(float(err[names.index(j)]), 1) for limb, j in LIMBS.items()}
                rec[label]["mean"] = round(float(err.mean()), 1)
            records.append(rec)
            args.json.write_text(json.dumps(records, indent=1))
            f = rec["final"]
            print(f"{path.name} frame {args.frame} starts {k}: {count[0]} evals, {cpu:.0f} cpu s, mean "
                  f"{rec['stage4']['mean']:.0f} -> {rec['stage5']['mean']:.0f} -> {f['mean']:.0f} mm; "
                  f"r arm {f['r_upper_arm']:.0f} / {f['r_forearm']:.0f} / {f['r_hand']:.0f}, "
                  f"l arm {f['l_upper_arm']:.0f} / {f['l_forearm']:.0f} / {f['l_hand']:.0f}, "
                  f"legs r {f['r_calf']:.0f} l {f['l_calf']:.0f}",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
