"""Would a gate on stage 5b's starts have kept its gains? Read from ``mocap init`` DEBUG logs.

    python benchmarks/init/limb_gate.py LOG [LOG ...]

Every ``limb starts`` line of ``pipeline.track.limb_search.limb_restarts`` (logger
``pipeline.track.limb_search`` at DEBUG; the init's lines start ``init:``) gives the fitted limb's
energy at the first layer, the grid's best start's there, and the XOR before and after the limb's
starts. The gate: run the starts only where the best start already scores below the fitted limb.
Prints, for gate open / shut, how many limbs improved by more than 1 % and the XOR gained.
"""

from __future__ import annotations

import collections
import re
import sys

LINE = re.compile(
    r"limb starts (\d+): first layer fitted ([\d.]+), best start ([\d.]+); energy ([\d.]+) -> ([\d.]+)"
)


def main(argv: list[str] | None = None) -> int:
    count: collections.Counter = collections.Counter()
    gain: dict = collections.defaultdict(float)
    for path in sys.argv[1:] if argv is None else argv:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                m = LINE.search(line)
                if m is None:
                    continue
                fitted, best, before, after = map(float, m.groups()[1:])
                gate = "gate open" if best < fitted else "gate shut"
                key = (gate, "improved" if after < 0.99 * before else "not")
                count[key] += 1
                gain[key] += before - after
    for key in sorted(count):
        print(f"{key[0]}, {key[1]}: {count[key]} limbs, XOR gain {gain[key]:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
