"""``mocap bench likelihood`` runs end to end at a tiny size and writes its JSON record."""

import json

from pipeline.cli import main


def test_bench_likelihood_tiny(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "likelihood", "--size", "64x48", "--poses", "4", "--repeats", "1",
               "--mesh", "ellipsoid", "--json", str(out)])
    assert rc == 0
    rec = json.loads(out.read_text())
    names = [c["likelihood"] for c in rec["cases"]]
    assert names == ["xor", "silhouette", "colour", "ciede2000", "mi", "gradual", "compressive",
                     "compressive-dct"]
    base = rec["cases"][0]
    assert base["ratio_vs_xor"] == 1.0
    for c in rec["cases"]:
        assert c["seconds_per_batch"] > 0 and 0 < c["pixel_fraction"] <= 1.0
    grad = rec["cases"][names.index("gradual")]
    assert grad["pixel_fraction"] < grad["pixel_fraction_last_layer"] <= 1.0
    comp = rec["cases"][names.index("compressive")]
    assert comp["k_first"] < comp["k_last"] and comp["m_first"] < comp["m_last"]
    assert "x XOR" in capsys.readouterr().out
