"""``mocap bench sessions`` (issue #6): the fixed benchmark set, here with the raster renderer (fast).

The Cycles path of the same command is what tests/test_synth_cycles.py exercises on a tiny session;
here the command's own work is checked: subjects made once into the cache, sessions reused from the
cache on a second run, a contact sheet per session, the JSON record.
"""

from __future__ import annotations

import json

import cv2
from shared_folder import SHARED_DATA, needs_shared

from pipeline.cli import main


@needs_shared("cmu/12_01.bvh")  # the benchmark's walk_A clip
def test_bench_sessions_raster_builds_then_reuses_the_cache(small_shape_space, mocap_assets, tmp_path):
    from pipeline.body import shape_space as ss

    space = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    args = ["bench", "sessions", "--renderer", "raster", "--frames", "2", "--size", "160x120",
            "--only", "walk_A", "--cache", str(tmp_path / "cache"), "--shape-space", str(space),
            "--data", str(SHARED_DATA / "cmu")]
    assert main(args + ["--json", str(tmp_path / "a.json")]) == 0
    first = json.loads((tmp_path / "a.json").read_text())
    (row,) = first["sessions"]
    assert row["name"] == "walk_A" and not row["cached"] and row["frames"] == 2
    assert row["raster_seconds_per_image"] > 0
    folder = tmp_path / "cache" / "walk_A_raster_160x120_f2"
    assert row["path"] == str(folder)
    sheet = cv2.imread(str(folder / "contact_sheet.png"))
    assert sheet.shape == (240, 320, 3)  # 4 cameras, 2 per row
    assert (tmp_path / "cache" / "subjects" / "A" / "subject.json").is_file()
    stamp = (folder / "cam_0" / "000000.png").stat().st_mtime_ns
    assert main(args + ["--json", str(tmp_path / "b.json")]) == 0
    again = json.loads((tmp_path / "b.json").read_text())["sessions"][0]
    assert again["cached"] and (folder / "cam_0" / "000000.png").stat().st_mtime_ns == stamp
    assert main(args + ["--only", "nope"]) == 2
