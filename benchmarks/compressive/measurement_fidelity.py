"""Which measurement keeps the compressive energy's ranking: DCT, sparse JL or Gaussian vs exact.

On one frame of a session with ground truth, 200 poses around the true pose (NOISE rad / m,
default 0.03, seed 0) are scored by the compressive likelihood (eq. 7.3.4) under the random-sign DCT and the
sparse JL measurement (three draws of each), and by the exact coefficient distance the measurements
approximate, ``||topK(w_obs) - topK(w_model)||^2 / ||topK(w_obs)||^2`` (mean over views). Prints the
Spearman rank correlation with the exact energy and the median relative error per layer.

    NUMBA_NUM_THREADS=1 python benchmarks/compressive/measurement_fidelity.py SESSION [FRAME [NOISE]]
"""

import sys

import numpy as np
from scipy.stats import spearmanr

from pipeline.body.loader import load_body
from pipeline.observe import compressive as cs
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.render.raster import render_colour
from pipeline.render.scene import SENTINEL_L
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker


def exact_energy(lik, poses: np.ndarray) -> np.ndarray:
    """Mean over views of ``||topK(w_obs) - topK(w_model)||^2 / ||topK(w_obs)||^2``, no measurement."""
    w_obs = cs.k_sparse(lik._w_obs, lik.k)
    den = np.sum(w_obs * w_obs, axis=1)
    screen = lik.scene.screen(poses)
    out = []
    for a in range(0, len(poses), 8):
        sc = lik.scene
        img = render_colour(screen[a : a + 8], sc.faces, sc.size, sc.colours[:, :1],
                            background=np.array([SENTINEL_L]), cull_backfaces=sc.cull_backfaces)[..., 0]
        d = np.where(img > SENTINEL_L / 2, img - lik._bg_channel[None], np.float32(0.0))
        w = cs.haar_k_sparse(d, lik.k)
        out.append(np.sum((w - w_obs[None]) ** 2, axis=-1) / den)
    return np.concatenate(out).mean(axis=1)


def main(sess: str, frame: int = 5, noise: float = 0.03) -> None:
    session = open_session(sess)
    body = load_body(f"{sess}/gt/subject")
    pose = np.load(f"{sess}/gt/poses.npz")["poses"][frame]
    poses = pose[None] + np.random.default_rng(0).normal(0, noise, (200, pose.size))
    for name in ("compressive", "compressive_single"):
        cfg = TrackConfig(likelihoods=name, silhouettes="background")
        obs = Observer(session, ObservationConfig(long_side=cfg.long_side, silhouettes=cfg.silhouettes))
        lik = Tracker(obs, body, cfg, fps=session.fps).likelihood(frame)
        for layer in (0, 9):
            lik.set_layer(layer)
            ex = exact_energy(lik, poses)
            print(f"{name} layer {layer}: K={lik.k} M={lik.m} exact energy {ex.min():.4f}..{ex.max():.4f}",
                  flush=True)
            for kind in ("dct", "sparse"):
                for seed in range(3):
                    lik.measurement, lik.rng = kind, np.random.default_rng(100 + seed)
                    lik.set_layer(layer)
                    e = lik(poses)
                    rho = spearmanr(e, ex).statistic
                    rel = np.median(np.abs(e - ex) / ex)
                    best = int(np.argmin(e)) == int(np.argmin(ex))
                    top10 = len(set(np.argsort(e)[:10]) & set(np.argsort(ex)[:10]))
                    print(f"  {kind:6s} seed {seed}: spearman {rho:.4f}  median rel err {rel:.4f}  "
                          f"max rel err {np.max(np.abs(e - ex) / ex):.4f}  same best {best}  "
                          f"top-10 overlap {top10}/10", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]), *(float(a) for a in sys.argv[3:4]))
