"""scripts/figure_cdmp.py end to end (small timing repeats). Budget: < 12 s."""

import pytest

from spil.io import load_json


@pytest.fixture(scope="module")
def figure_cdmp(import_script):
    return import_script("figure_cdmp")


def test_figure_cdmp_main(tmp_path, figure_cdmp):
    json_path = tmp_path / "out.json"
    result = figure_cdmp.main(["--json", str(json_path), "--out", str(tmp_path), "--repeats", "3"])
    assert load_json(json_path) == result
    assert set(result) == {"goal_adaptation", "steep_change", "exploration", "speed"}
    for key, limit in (("goal_adaptation", 35.0), ("steep_change", 55.0)):
        r = result[key]
        assert set(r) == {"limit_deg", "dmp_max_deg", "cdmp_max_deg"}
        assert r["limit_deg"] == limit
        assert r["cdmp_max_deg"] < limit < r["dmp_max_deg"]
    e = result["exploration"]
    assert set(e) == {"n_rollouts", "dmp_violations", "cdmp_violations"}
    assert e["n_rollouts"] == 1000 and e["cdmp_violations"] == 0 and e["dmp_violations"] > 50
    assert set(result["speed"]) == {"rollout_7dof_1000_s"}
    assert 0 < result["speed"]["rollout_7dof_1000_s"] < 1.0
    for name in ("goal_adaptation", "steep_change", "exploration"):
        assert (tmp_path / f"figure_cdmp_{name}.png").stat().st_size > 1000
