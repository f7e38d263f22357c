"""``mocap batch`` (issue #18): manifest refusals, Ray in local mode, faults, resume, two nodes."""

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.batch.manifest import TRACK_OPTIONS, load_manifest
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.run import track_session
from pipeline.track.tracker import TrackConfig

SETTINGS = {"particles": 10, "layers": 2, "popsize": 10, "resolution": 96, "seed": 1}
SMALL = TrackConfig(particles=10, layers=2, popsize=10, long_side=96, seed=1)
OUTPUTS = ("motion.bvh", "motion.asf", "motion.amc", "joints.csv")


def tiny_take(folder: Path, seed: int, frames: int = 3) -> Path:
    """A raster session of the capsule body walking: 2 cameras of 96 x 72, a few frames."""
    config = SynthConfig(frames=frames, start=20 + 5 * seed, rig=RingRig(count=2, size=(96, 72)), seed=seed)
    return make_session(read_bvh(DEMO_CLIP), folder, config=config)


def write_manifest(path: Path, body: str, settings: dict = SETTINGS) -> Path:
    lines = ['output = "runs"', "[settings]"] + [f"{k} = {json.dumps(v)}" for k, v in settings.items()]
    path.write_text("\n".join(lines) + "\n" + body, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    for i, name in enumerate(("take01", "take02")):
        tiny_take(root / "cap" / name, i)
    return root


# ---- the manifest is refused before any work -------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "settings", "message"),
    [
        ('[[take]]\nsession = "cap/nothere"\nperformer = "A"\n', SETTINGS, "session folder not found"),
        ('[[take]]\nsession = "cap/zz*"\nperformer = "A"\n', SETTINGS, "no session folder matches"),
        ('[[take]]\nsession = "cap/take01"\nperformer = "A"\n', {"particle": 10}, "did you mean 'particles'"),
        ('[[take]]\nsession = "cap/take01"\nperformer = "A"\nspeed = 2\n', SETTINGS, "unknown key 'speed'"),
        ('[[take]]\nsession = "cap/take01"\nperformer = "A"\nout = "x"\n', SETTINGS, "unknown key 'out'"),
        (
            '[performer.B]\nbody = "capsule"\n[[take]]\nsession = "cap/take01"\nperformer = "A"\n',
            SETTINGS,
            "performer 'B' has no take",
        ),
        ('[[take]]\nsession = "cap/take01"\n', SETTINGS, "'performer'"),
        ("", SETTINGS, "no [[take]]"),
        ('[[take]]\nsession = "cap/take01"\nperformer = "A"\n', {"likelihood": "magic"}, "likelihood"),
        ('[[take]]\nsession = "cap/take01"\nperformer = "A"\n', {"optimiser": "pso"}, "invalid choice"),
        ('[[take]\nsession = "cap/take01"\n', SETTINGS, "not valid TOML"),
    ],
)
def test_a_bad_manifest_is_refused_in_one_line(captures, tmp_path, capsys, body, settings, message):
    shutil.copytree(captures / "cap" / "take01", tmp_path / "cap" / "take01")
    manifest = write_manifest(tmp_path / "batch.toml", body, settings)
    assert main(["batch", str(manifest)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert str(manifest) in err
    assert not (tmp_path / "runs").exists()


def test_the_line_of_a_bad_key_is_named(captures, tmp_path):
    shutil.copytree(captures / "cap" / "take01", tmp_path / "cap" / "take01")
    body = '[[take]]\nsession = "cap/take01"\nperformer = "A"\n[[take]]\nsession = "cap/take01"\nname = "b"\n'
    body += 'performer = "A"\nlayer = 3\n'
    manifest = write_manifest(tmp_path / "batch.toml", body, {})
    with pytest.raises(InputError, match="unknown key 'layer'") as info:
        load_manifest(manifest)
    assert info.value.line == manifest.read_text().splitlines().index("layer = 3") + 1


def test_settings_are_the_track_options_and_takes_override_them(captures):
    # every long option of `mocap track` is a settings key, except what the batch sets itself
    from pipeline.commands import track

    parser = argparse.ArgumentParser()
    track.add_arguments(parser)
    longs = {o[2:] for a in parser._actions for o in a.option_strings if o.startswith("--")}
    assert set(TRACK_OPTIONS) == longs - {"subject", "out", "resume", "help"}
    body = (
        '[[take]]\nsession = "cap/take*"\nperformer = "A"\nframes = "0:2"\ntemporal = "constant_velocity"\n'
    )
    m = load_manifest(write_manifest(captures / "m.toml", body))
    assert [t.name for t in m.takes] == ["take01", "take02"]
    args = m.takes[1].track_args("S")
    assert (args.frames, args.temporal, args.particles) == ("0:2", "constant_velocity", 10)
    assert m.performers["A"].take == "take01" and m.performers["A"].run_init


def test_without_ray_the_command_says_what_to_install(captures, monkeypatch, capsys):
    body = '[[take]]\nsession = "cap/take01"\nperformer = "A"\n'
    manifest = write_manifest(captures / "m2.toml", body)
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees when it is not installed
    assert main(["batch", str(manifest)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("pip install mocap-pipeline[batch]") and len(err.splitlines()) == 1


def _warm_in_child(log: str) -> None:
    from pipeline.batch.node import warm_once

    def warm_up() -> None:
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        time.sleep(0.5)  # long enough for the other process to arrive while this one holds the lock

    warm_once("test", warm_up)


def test_the_warm_up_runs_once_per_node_however_many_workers_start(tmp_path, monkeypatch):
    import multiprocessing

    monkeypatch.setenv("MOCAP_NUMBA_CACHE", str(tmp_path / "node"))
    log = tmp_path / "warm.log"
    procs = [
        multiprocessing.get_context("fork").Process(target=_warm_in_child, args=(str(log),)) for _ in range(3)
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=30)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    assert len(log.read_text().split()) == 1  # one compiled, the others waited and found the marker
    assert (tmp_path / "node" / "warm-test.done").is_file()


# ---- Ray in local mode (2 CPUs) ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def batch_run(captures):
    pytest.importorskip("ray")
    bad = captures / "cap" / "take03"  # a take whose input is bad: its calibration is missing
    shutil.copytree(captures / "cap" / "take01", bad)
    (bad / "calibration.toml").unlink()
    # performer A's subject is fitted once (a tiny capsule init on take01) and serves all three takes
    body = '[performer.A]\nbody = "capsule"\nparticles = 4\nlayers = 2\nrefine-evals = 0\nno-shape = true\n'
    body += '[[take]]\nsession = "cap/take*"\nperformer = "A"\n'
    manifest = write_manifest(captures / "batch.toml", body)
    t0 = time.perf_counter()
    status = main(["batch", str(manifest), "--workers", "2"])
    return manifest, status, time.perf_counter() - t0


def test_the_batch_tracks_every_take_like_mocap_track(batch_run, captures, tmp_path):
    manifest, status, _ = batch_run
    report = json.loads((captures / "runs" / "batch_report.json").read_text())
    rows = {r["take"]: r for r in report["takes"]}
    assert rows["take01"]["status"] == rows["take02"]["status"] == "done"
    assert rows["take01"]["frames"] == 3 and rows["take01"]["mpjpe_mm"] > 0 and 0 < rows["take01"]["iou"] <= 1
    # each task ran its kernels on its declared CPU (cpus_per_task = 1), from a node-local numba cache
    assert rows["take01"]["threads"] == rows["take02"]["threads"] == 1
    assert "mocap-numba" in rows["take01"]["numba_cache"] or os.environ.get("NUMBA_CACHE_DIR")
    # the same take through track_session directly: the same files
    subject = captures / "runs" / "subjects" / "A"
    assert json.loads((subject / "init" / "summary.json").read_text())["body"] == "capsule"
    ref = track_session(captures / "cap" / "take02", subject, tmp_path, SMALL)
    for name in OUTPUTS:
        assert (tmp_path / name).read_bytes() == (captures / "runs" / "take02" / name).read_bytes(), name
    assert rows["take02"]["mpjpe_mm"] == pytest.approx(ref["evaluation"]["mpjpe_mean_mm"])


def test_a_bad_take_fails_alone_with_its_error(batch_run, captures, capsys):
    _, status, _ = batch_run
    assert status == 1  # some take failed
    rows = {r["take"]: r for r in json.loads((captures / "runs" / "batch_report.json").read_text())["takes"]}
    assert rows["take03"]["status"] == "failed"
    assert "calibration" in rows["take03"]["error"] and "\n" not in rows["take03"]["error"]


def test_resume_skips_finished_takes(batch_run, captures):
    manifest, _, first = batch_run
    before = (captures / "runs" / "take01" / "motion.bvh").stat().st_mtime_ns
    fitted = (captures / "runs" / "subjects" / "A" / "init" / "summary.json").stat().st_mtime_ns
    assert main(["batch", str(manifest), "--workers", "2", "--resume"]) == 1  # take03 is still bad
    rows = {r["take"]: r for r in json.loads((captures / "runs" / "batch_report.json").read_text())["takes"]}
    assert rows["take01"]["status"] == rows["take02"]["status"] == "skipped"
    assert rows["take01"]["mpjpe_mm"] > 0  # the figures of the finished run are kept
    assert (captures / "runs" / "take01" / "motion.bvh").stat().st_mtime_ns == before
    assert (captures / "runs" / "subjects" / "A" / "init" / "summary.json").stat().st_mtime_ns == fitted


# ---- slow: a killed worker, two nodes ------------------------------------------------------------


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")])
    return env


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_resumes_to_the_same_outputs(tmp_path):
    pytest.importorskip("ray")
    tiny_take(tmp_path / "cap" / "long", 0, frames=8)
    subject = tmp_path / "cap" / "long" / "gt" / "subject"
    settings = {**SETTINGS, "particles": 40, "layers": 5, "popsize": 20}
    body = '[performer.A]\nsubject = "cap/long/gt/subject"\n[[take]]\nsession = "cap/long"\nperformer = "A"\n'
    manifest = write_manifest(tmp_path / "batch.toml", body, settings)
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "--progress", "lines", "batch", str(manifest), "--workers", "1"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    take = tmp_path / "runs" / "long"
    deadline = time.time() + 300
    killed = None
    while time.time() < deadline and proc.poll() is None:
        ckpt = take / "checkpoint.npz"
        try:
            done = len(np.load(ckpt)["frames"]) if ckpt.is_file() else 0
        except (OSError, ValueError, KeyError):
            done = 0
        if 2 <= done < 8:
            pid = int((take / "batch_attempts.txt").read_text().split()[0])
            os.kill(pid, signal.SIGKILL)
            killed = done
            break
        time.sleep(0.05)
    out, _ = proc.communicate(timeout=600)
    assert killed is not None, out
    assert proc.returncode == 0, out
    row = json.loads((tmp_path / "runs" / "batch_report.json").read_text())["takes"][0]
    assert row["status"] == "done" and row["attempts"] == 2, row
    ref = tmp_path / "ref"
    config = TrackConfig(particles=40, layers=5, popsize=20, long_side=96, seed=1)
    track_session(tmp_path / "cap" / "long", subject, ref, config)
    for name in OUTPUTS:
        assert (ref / name).read_bytes() == (take / name).read_bytes(), name
    np.testing.assert_array_equal(np.load(ref / "pose.npz")["poses"], np.load(take / "pose.npz")["poses"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_nodes_share_the_takes(captures, tmp_path):
    pytest.importorskip("ray")
    ray_cli = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    head = subprocess.Popen(
        [ray_cli, "start", "--head", "--block", "--num-cpus", "1", "--port", str(port), "--include-dashboard",
         "false", "--node-ip-address", "127.0.0.1"], env=_env(),
    )  # fmt: skip
    worker = None
    try:
        time.sleep(15)
        worker = subprocess.Popen(
            [ray_cli, "start", "--block", "--num-cpus", "1", f"--address=127.0.0.1:{port}",
             "--node-ip-address", "127.0.0.1"], env=_env(),
        )  # fmt: skip
        time.sleep(15)
        for name in ("take01", "take02"):
            shutil.copytree(captures / "cap" / name, tmp_path / "cap" / name)
        body = '[performer.A]\nsubject = "cap/take01/gt/subject"\n'
        body += '[[take]]\nsession = "cap/take*"\nperformer = "A"\n'
        manifest = write_manifest(tmp_path / "batch.toml", body)
        assert main(["batch", str(manifest), "--address", f"127.0.0.1:{port}"]) == 0
        report = json.loads((tmp_path / "runs" / "batch_report.json").read_text())
        assert report["ray"]["nodes"] == 2
        assert len(report["takes_per_node"]) == 2, report["takes_per_node"]  # each node tracked a take
    finally:
        for p in (worker, head):
            if p is not None:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout=60)
        current = Path("/tmp/ray/ray_current_cluster")  # `ray start` leaves its address behind
        if current.is_file() and current.read_text().strip().endswith(f":{port}"):
            current.unlink()


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_resume_finishes_the_same(tmp_path):
    pytest.importorskip("ray")
    for i, name in enumerate(("t1", "t2")):
        tiny_take(tmp_path / "cap" / name, i, frames=6)
    body = '[performer.A]\nsubject = "cap/t1/gt/subject"\n[[take]]\nsession = "cap/t*"\nperformer = "A"\n'
    manifest = write_manifest(tmp_path / "batch.toml", body)
    argv = [sys.executable, "-m", "pipeline", "--progress", "lines", "batch", str(manifest), "--workers", "1"]
    proc = subprocess.Popen(argv, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)  # fmt: skip
    ckpt = tmp_path / "runs" / "t1" / "checkpoint.npz"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not ckpt.is_file():
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends: the whole process group
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "interrupted" in out.splitlines()[-1]
    report = json.loads((tmp_path / "runs" / "batch_report.json").read_text())
    assert report["interrupted"] and {r["status"] for r in report["takes"]} <= {"interrupted", "done"}
    assert main(["batch", str(manifest), "--workers", "1", "--resume"]) == 0
    rows = json.loads((tmp_path / "runs" / "batch_report.json").read_text())["takes"]
    assert all(r["status"] in ("done", "skipped") for r in rows), rows
    for name in ("t1", "t2"):
        ref = tmp_path / f"ref_{name}"
        track_session(tmp_path / "cap" / name, tmp_path / "cap" / "t1" / "gt" / "subject", ref, SMALL)
        for f in OUTPUTS:
            assert (ref / f).read_bytes() == (tmp_path / "runs" / name / f).read_bytes(), (name, f)
