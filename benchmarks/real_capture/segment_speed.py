#!/usr/bin/env python
# Usage: see docs/real_capture.md (run with PYTHONPATH at the checkout).
"""Segmentation cost per 1080x1920 image: MediaPipe detect, against decoding the same frame (baseline,
same loop). Wall and process CPU time (the machine is shared: CPU time is what a quiet core would take)."""

import sys
import time

from pipeline.observe.segment import MediaPipeDetector
from pipeline.track.run import open_session

s = open_session(sys.argv[1])
cam = sys.argv[2]
frames = range(int(sys.argv[3]), int(sys.argv[4]))
s.cache_frames = 0
d = MediaPipeDetector()
d.detect(s.frame(cam, frames.start))  # warm
dec_w = dec_c = det_w = det_c = 0.0
for f in frames:
    w, c = time.perf_counter(), time.process_time()
    img = s.frame(cam, f)
    w2, c2 = time.perf_counter(), time.process_time()
    d.detect(img)
    w3, c3 = time.perf_counter(), time.process_time()
    dec_w += w2 - w
    dec_c += c2 - c
    det_w += w3 - w2
    det_c += c3 - c2
n = len(frames)
print(
    f"{cam} {img.shape[1]}x{img.shape[0]}, {n} frames: detect {det_w / n:.3f} s wall / "
    f"{det_c / n:.3f} s CPU per image; decode {dec_w / n:.3f} s wall / {dec_c / n:.3f} s CPU; "
    f"detect/decode (CPU) {det_c / max(dec_c, 1e-9):.1f}x"
)
