#!/bin/bash
# Usage: benchmarks/real_capture/track_timing.sh DIR   (DIR holds P2S, P2S_BG, SUBJ_A, SUBJ_C of
# docs/real_capture.md). The three runs of the report, a b c a b c, on frames 0-5, so that their
# seconds per frame are measured in one period of the shared machine's load; prints the median per
# run over frames 1-5 of both rounds (frame 0 carries the start-up) and the ratios against (b).
set -euo pipefail
R=$(realpath "$1")
OUT=$(mktemp -d)
M="nice -n 10 mocap -q track"
for rep in 1 2; do
  $M "$R/P2S" --subject "$R/SUBJ_A" --out "$OUT/a$rep" --frames 0:6 --likelihood silhouette+keypoints
  $M "$R/P2S" --subject "$R/SUBJ_A" --out "$OUT/b$rep" --frames 0:6 --likelihood silhouette --no-reinit
  $M "$R/P2S_BG" --subject "$R/SUBJ_C" --out "$OUT/c$rep" --frames 0:6 --likelihood silhouette \
    --silhouettes background
done
python - "$OUT" <<'PY'
import json, sys
import numpy as np
out = sys.argv[1]
med = {k: float(np.median([s for r in (1, 2) for s in
                           json.load(open(f"{out}/{k}{r}/timings.json"))["per_frame_seconds"][1:]]))
       for k in "abc"}
for k, v in med.items():
    print(f"{k}: {v:.2f} s/frame, {v / med['b']:.2f}x (b)")
PY
rm -rf "$OUT"
