"""``mocap bench optimisers``: a tiny run through the real command line, checking the JSON schema."""

from __future__ import annotations

import json

import numpy as np

from pipeline.cli import main


def test_bench_optimisers_writes_the_issue_schema(tmp_path, capsys):
    out = tmp_path / "bench"
    js = tmp_path / "r.json"
    rc = main(["bench", "optimisers", "--runs", "2", "--evals", "160", "--dim", "4", "--seed", "3",
               "--functions", "ackley,rosenbrock", "--out", str(out), "--json", str(js), "--no-overhead"])
    assert rc == 0
    rec = json.loads(js.read_text())
    assert set(rec["functions"]) == {"ackley", "rosenbrock"}
    for per in rec["functions"].values():
        assert set(per) == {"apf", "pso", "cmaes", "pycma", "cma_annealing", "cma_annealing_first"}
        for m in per.values():
            assert set(m) >= {"evals", "mean_best", "std_best", "final_mean", "final_std"}
            assert len(m["evals"]) == len(m["mean_best"]) == len(m["std_best"])
            assert m["evals"][-1] == 160 and {40, 80} <= set(m["evals"])
            assert np.all(np.diff(m["mean_best"]) <= 1e-12), "mean best-so-far cannot increase"
            assert m["final_mean"] == m["mean_best"][-1]
    assert (out / "ackley.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "table.md").read_text()
    assert "| ackley" in table and "CMA-ES (pycma)" in table and "40 | 80 | 160" in table
    assert "CMA-Annealing" in capsys.readouterr().out


def test_bench_layer_diagnostics_and_start_fraction(tmp_path):
    out = tmp_path / "bench"
    js = tmp_path / "r.json"
    rc = main(["bench", "optimisers", "--runs", "2", "--evals", "400", "--dim", "3",
               "--functions", "griewank",
               "--methods", "cma_annealing,cma_annealing_first", "--start-fraction", "0.1", "--layers",
               "--out", str(out), "--json", str(js), "--no-overhead"])
    assert rc == 0
    rec = json.loads(js.read_text())
    assert rec["settings"]["start_fraction"] == 0.1
    for variant in rec["layers"]["griewank"].values():
        assert len(variant["spread"]) == len(variant["layer_best"]) == 2  # 400 / 200 particles
        assert variant["final_median"] <= variant["layer_best"][0]
    assert (out / "layers_griewank_start0.1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "table_start0.1.md").exists() and (out / "griewank_start0.1.png").exists()
    assert main(["bench", "optimisers", "--runs", "1", "--layers", "--no-overhead"]) == 2


def test_bench_rejects_unknown_function(capsys):
    assert main(["bench", "optimisers", "--functions", "sphere", "--runs", "1", "--no-overhead"]) == 2
    assert "sphere" in capsys.readouterr().err
