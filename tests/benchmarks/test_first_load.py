"""The first-load benchmark's synthetic table and its run on a small sweep."""

from __future__ import annotations

from benchmarks import first_load
from designkit.common import FEATURES, MECHANISMS


def test_the_synthetic_table_has_a_run_per_point_in_the_training_table_s_form(tmp_path, capsys):
    points = [{"theta": t, "phi": 30.0, "s_over_r": s, "seed": k} for t in (10.0, 20.0, 30.0)
              for s in (2.0, 6.0, 12.0) for k in (1, 2)]
    table = first_load.synthetic_table(points)
    assert len(table) == len(points) and set(FEATURES) <= set(table.columns)
    assert set(table["mechanism"]) <= set(MECHANISMS) and table[["E_m", "E_K"]].stack().between(0, 1).all()
    assert first_load.synthetic_table(points).equals(table)              # the same table each time
    sweep = tmp_path / "small.toml"
    sweep.write_text('name = "small"\nfidelity = "quick"\n' + "".join(
        f"[[points]]\ntheta = {p['theta']}\nphi = {p['phi']}\ns_over_r = {p['s_over_r']}\nseed = {p['seed']}\n"
        for p in points))
    assert first_load.main(["--sweep", str(sweep)]) == 0                 # designkit's default families
    out = capsys.readouterr().out
    assert "18 runs at 3 slopes (1 phi)" in out and "bootstrap refits" in out and "temperature" in out
    assert "model cache entry:" in out and out.count("an answer at theta/phi") == 3
