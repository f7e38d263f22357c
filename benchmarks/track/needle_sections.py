"""The fitted needles against the true body, read along the same needles (thesis 4.3.1).

For a ground-truth SUBJECT (a MakeHuman body) and fitted needle SUBJECTs: the truth's surface is read
along the needles of a layout built on the truth's own skeleton
(:meth:`pipeline.body.needle.NeedleLayout.surface_lengths`), so each needle is compared with where
the true skin is from the true bone. Prints per segment the mean |fitted - true| needle (mm) and
the mean signed difference, and per torso disk the front (-Y) and back (+Y) needles and the
cross-section's middle relative to the spine (negative: in front). Usage::

    python benchmarks/track/needle_sections.py GT_SUBJECT NEEDLE_SUBJECT [NEEDLE_SUBJECT ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.body.loader import load_body
from pipeline.body.needle import needle_layout, parse_needles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("truth", type=Path, help="ground-truth MakeHuman SUBJECT folder")
    ap.add_argument("needle", nargs="+", type=Path, help="fitted needle SUBJECT folders")
    args = ap.parse_args()
    truth = load_body(args.truth)
    for folder in args.needle:
        body = load_body(folder)
        layout, lengths, _ = parse_needles(json.loads((folder / "subject.json").read_text()), body.skeleton)
        true_layout = needle_layout(truth.skeleton, layout.segments)
        want = true_layout.surface_lengths(truth.mesh.vertices, truth.mesh.faces)
        print(f"\n{folder} against {args.truth} (mm; NaN: a needle that starts outside the true skin)")
        print(f"  {'segment':12s} {'|fit - true|':>12s} {'fit - true':>11s} {'read':>6s}")
        for k, seg in enumerate(layout.segments):
            sl = layout.segment_slices[k]
            d = 1000 * (lengths[sl] - want[sl])
            ok = np.isfinite(d)
            mean_abs, mean = np.abs(d[ok]).mean(), d[ok].mean()
            print(f"  {seg.name:12s} {mean_abs:12.1f} {mean:11.1f} {ok.sum():3d}/{ok.size}")
        k = layout.segment_index("torso")
        seg = layout.segments[k]
        fit = 1000 * lengths[layout.segment_slices[k]].reshape(seg.n_disks, seg.n_slices)
        tru = 1000 * want[layout.segment_slices[k]].reshape(seg.n_disks, seg.n_slices)
        q = seg.n_slices // 4  # slice q points along +Y (the back), 3q along -Y (the front)
        hips = body.skeleton.rest_positions[body.skeleton.index("Hips"), 2]
        print("  torso disk (height above Hips, m): front / back, middle; fitted vs true")
        for d in range(seg.n_disks):
            z = layout.disk_centres[k][d, 2] - hips
            cells = [f"{t[d, 3 * q]:4.0f} / {t[d, q]:4.0f}, {(t[d, q] - t[d, 3 * q]) / 2:+4.0f}"
                     for t in (fit, tru)]  # fmt: skip
            print(f"    {d} ({z:+.3f}): {cells[0]}   vs {cells[1]}")


if __name__ == "__main__":
    main()
