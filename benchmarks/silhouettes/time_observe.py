"""Seconds per frame of ``Observer.observe`` on one session (background subtraction, 320 px).

Run it with the old and the new code alternately (``PYTHONPATH`` pointing at each checkout) and
compare the ratio, never absolute times from different runs::

    PYTHONPATH=$PWD python benchmarks/silhouettes/time_observe.py SESSION 1,5,9,13,17,21,25,29
"""

import sys
import time
from pathlib import Path

from pipeline.io.session import Session
from pipeline.observe.observations import ObservationConfig, Observer

path, frames = Path(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")]
observer = Observer(Session.open(path), ObservationConfig(long_side=320, silhouettes="background"))
observer.observe(frames[0])  # warm-up: compiled kernels, floor maps
start = time.perf_counter()
for f in frames:
    observer.observe(f)
print(f"{(time.perf_counter() - start) / len(frames):.4f}")
