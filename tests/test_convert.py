"""``mocap convert``: BVH <-> ASF/AMC <-> joints.csv through the real command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

from pipeline.cli import main
from pipeline.io.asf_amc import read_amc
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.motion_fk import motion_positions

REPO = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA
CMU = DATA / "cmu"
DEMO = REPO / "assets" / "demo" / "walk_12_01.bvh"
GOLDEN = REPO / "tests" / "data" / "motion"

needs_data = needs_shared()


def test_demo_clip_is_a_short_cm_walk_with_attribution():
    m = read_bvh(DEMO)
    assert m.num_frames == 150 and len(m.skeleton.joints) == 31
    assert DEMO.stat().st_size < 300_000
    p = motion_positions(m)
    assert 0.8 < p[:, 0, 2].mean() < 1.0  # hips height in metres with the default cm
    assert "NSF EIA-0196217" in (DEMO.parent / "ATTRIBUTION.md").read_text()


@needs_data
def test_demo_clip_is_faithful_to_the_cmu_file():
    src = read_bvh(CMU / "12_01.bvh", units=0.0254 / 0.45)
    demo = read_bvh(DEMO)
    np.testing.assert_allclose(motion_positions(demo), motion_positions(src)[1:151], atol=1e-6)


def test_bvh_to_joints_csv_is_the_fk(tmp_path, capsys):
    out = tmp_path / "joints.csv"
    assert main(["convert", str(DEMO), str(out), "--frames", "10:20"]) == 0
    assert "10 frames" in capsys.readouterr().out
    j = read_joints_csv(out)
    m = read_bvh(DEMO)
    assert j.names == tuple(m.skeleton.names)
    assert j.frames.tolist() == list(range(10))
    np.testing.assert_allclose(j.positions, motion_positions(m)[10:20], atol=1e-6)
    assert out.read_text().startswith("frame,joint,x,y,z\n0,Hips,")


def test_bvh_to_asf_amc_writes_both_and_reads_back(tmp_path):
    assert main(["convert", str(DEMO), str(tmp_path / "walk.amc")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.amc", "walk.asf"]
    back = read_amc(tmp_path / "walk.amc", frame_time=1 / 120)  # the .asf beside it by default
    m = read_bvh(DEMO)
    idx = [0] + [back.skeleton.index(n) for n in m.skeleton.names[1:]]
    np.testing.assert_allclose(motion_positions(back)[:, idx], motion_positions(m), atol=1e-6)
    # and back to BVH keeping the channels: the original joints come back at the same places
    assert main(["convert", str(tmp_path / "walk.asf"), str(tmp_path / "rest.bvh")]) == 0
    assert main(["convert", str(tmp_path / "walk.amc"), str(tmp_path / "again.bvh"), "--order", "keep"]) == 0
    again = read_bvh(tmp_path / "again.bvh")
    idx = [0] + [again.skeleton.index(n) for n in m.skeleton.names[1:]]
    np.testing.assert_allclose(motion_positions(again)[:, idx], motion_positions(m), atol=1e-6)


@needs_data
def test_amc_with_explicit_asf_to_bvh_in_metres(tmp_path):
    out = tmp_path / "o.bvh"
    assert (
        main(
            [
                "convert",
                str(CMU / "01_01.amc"),
                str(out),
                "--asf",
                str(CMU / "01.asf"),
                "--frames",
                "0:40",
                "--out-scale",
                "m",
            ]
        )
        == 0
    )
    got = read_bvh(out, units="m")
    ref = read_amc(CMU / "01_01.amc").frames(0, 40)
    # %.6f in metres rounds each offset and translation to 1 micrometre, which adds up along a chain
    np.testing.assert_allclose(motion_positions(got), motion_positions(ref), atol=5e-6)
    assert all(j.rotation_order == "ZXY" for j in got.skeleton.joints)


BAD_CASES = {
    "truncated": ("tiny.bvh", lambda t: t[: len(t) - 60], "expected 15 values"),
    "count": ("tiny.bvh", lambda t: t.replace("\n1.500000 ", "\n1.500000 7.0 "), "found 16"),
    "token": ("tiny.bvh", lambda t: t.replace("91.000000", "ninety-one"), "found 'ninety-one'"),
    "no_motion": ("tiny.bvh", lambda t: t[: t.index("MOTION")], "no MOTION section"),
    "no_hierarchy": ("tiny.bvh", lambda t: t.replace("HIERARCHY", "", 1), "expected 'HIERARCHY'"),
    "nan": ("tiny.bvh", lambda t: t.replace("92.000000", "NaN"), "expected a finite number"),
    "amc_bone": ("tiny.amc", lambda t: t.replace("\nHead ", "\nTail ", 1), "bone 'Tail'"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_input_is_one_line_exit_2_and_no_output(case, tmp_path, capsys):
    name, edit, phrase = BAD_CASES[case]
    src = tmp_path / name
    src.write_text(edit((GOLDEN / name).read_text()))
    if name.endswith(".amc"):
        (tmp_path / "tiny.asf").write_text((GOLDEN / "tiny.asf").read_text())
    before = set(tmp_path.iterdir())
    for out in ("out.bvh", "out.csv", "out.amc"):
        assert main(["convert", str(src), str(tmp_path / out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("mocap convert: error: ")
        assert f"{src}:" in err and phrase in err, err
        assert set(tmp_path.iterdir()) == before  # nothing written, no temporary files


def test_unknown_types_and_missing_files_exit_2(tmp_path, capsys):
    assert main(["convert", str(DEMO), str(tmp_path / "o.fbx")]) == 2
    assert "unknown output type '.fbx'" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "none.bvh"), str(tmp_path / "o.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "j.csv").write_text("frame,joint,x,y,z\n")
    assert main(["convert", str(tmp_path / "j.csv"), str(tmp_path / "o.bvh")]) == 2
    assert "inverse kinematics" in capsys.readouterr().err
    assert main(["convert", str(DEMO), str(tmp_path / "o.bvh"), "--order", "QXY"]) == 2
    assert main(["convert", str(DEMO), str(tmp_path / "o.bvh"), "--scale", "parsec"]) == 2
    assert main(["convert", str(DEMO), str(tmp_path / "o.bvh"), "--frames", "5:2"]) == 2
    assert list(tmp_path.iterdir()) == [tmp_path / "j.csv"]


def test_subprocess_prints_one_line_and_exits_2(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text((GOLDEN / "tiny.bvh").read_text().replace("91.000000", "9l.0"))
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline", "convert", str(bad), str(tmp_path / "o.csv")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert f"{bad}:34:" in proc.stderr and "found '9l.0'" in proc.stderr
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.slow  # bvhio alone takes seconds on 01_01.bvh
@needs_data
def test_bench_io_runs_and_reports_ratios(tmp_path, capsys):
    pytest.importorskip("bvhio")
    out = tmp_path / "io.json"
    assert (
        main(["bench", "io", "--poses", "300", "--loop-poses", "10", "--repeat", "1", "--json", str(out),
              "--data", str(DATA / "cmu")])
        == 0
    )
    import json

    r = json.loads(out.read_text())
    assert r["bvh"]["frames"] == 2752 and r["amc"]["frames"] == 2751 and r["fk"]["poses"] == 300
    for key in ("bvh", "amc", "fk"):
        assert r[key]["ratio"] > 0
    assert r["fk"]["max_abs_difference_m"] < 1e-9
    assert "parse 01_01.bvh vs bvhio" in capsys.readouterr().out


def test_joints_csv_round_trip_and_bad_rows(tmp_path):
    from pipeline.core.errors import InputError
    from pipeline.io.joints_csv import JointPositions, parse_joints_csv, write_joints_csv

    rng = np.random.default_rng(1)
    jp = JointPositions(("Hips", "Head"), rng.normal(size=(4, 2, 3)), np.arange(4))
    write_joints_csv(tmp_path / "j.csv", jp)
    back = read_joints_csv(tmp_path / "j.csv")
    assert back.names == jp.names and back.frames.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(back.positions, jp.positions, atol=5e-7)
    good = (tmp_path / "j.csv").read_text().split("\n")
    cases = {
        "x": (4, "expected numbers for x, y, z"),
        "nan": (4, "expected finite x, y, z"),
        "order": (5, "expected joint 'Head'"),
        "short": (len(good) - 1, "truncated"),
    }
    for kind, (line, phrase) in cases.items():
        lines = list(good)
        if kind == "x":
            lines[3] = lines[3].rsplit(",", 1)[0] + ",abc"
        elif kind == "nan":
            lines[3] = lines[3].rsplit(",", 1)[0] + ",nan"
        elif kind == "order":
            lines[4] = lines[4].replace("Head", "Hips")
        else:
            lines = lines[:-2] + [""]
        with pytest.raises(InputError) as info:
            parse_joints_csv("\n".join(lines), path="j.csv")
        assert info.value.line == line and phrase in str(info.value), (kind, str(info.value))
