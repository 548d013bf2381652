"""scripts/bad_input_battery.py, the whole battery (about 3,200 inputs, 15-25 s): no unclear
crash, no silently wrong result, no hang, and the committed report is the current one."""

import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "bad_input_battery.py"
REPORT = ROOT / "results" / "bad_input_battery.json"


def _battery():
    spec = importlib.util.spec_from_file_location("bad_input_battery", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_the_whole_battery_fails_clearly_or_answers_right():
    battery = _battery()
    report = battery.run(timeout=30.0)
    assert report["n_cases"] == report["n_cases_in_battery"] >= 2500
    totals = report["totals"]
    assert list(totals) == list(battery.OUTCOMES)  # clear, valid, unclear, wrong, hang
    assert totals["unclear"] == totals["wrong"] == totals["hang"] == 0, report["problems"]
    assert totals["clear"] > 0 and totals["valid"] > 0
    groups = ("via_reach", "gmm_load", "icub_load", "json", "policy_search", "cli")
    groups += ("goal_env", "reset_options", "env_ids")
    for group in (*groups, "policy_search_faults"):
        assert sum(report["by_group"][group].values()) > 0, group
    # the committed report is regenerated whenever the battery or its outcomes change
    committed = json.loads(REPORT.read_text())
    assert committed["n_cases_in_battery"] == report["n_cases_in_battery"]
    assert committed["totals"] == totals and committed["by_group"] == report["by_group"]


def test_the_classifier_tells_clear_from_unclear_and_wrong():
    battery = _battery()
    import numpy as np

    def raw_numpy_error():
        np.linalg.cholesky(-np.eye(2))

    def spil_error():
        from spil.imitation.adaptation.phase import LinearPhase

        LinearPhase("2")

    cases = {
        "unclear": battery.Case("t", "linalg", raw_numpy_error),
        "clear": battery.Case("t", "spil", spil_error),
        "wrong": battery.Case("t", "accepted", lambda: 1.0),
        "valid": battery.Case("t", "ok", lambda: np.ones(2), False, lambda r: r.sum() == 2),
    }
    for outcome, case in cases.items():
        assert battery.classify(case, 5.0)[0] == outcome
    zero = battery.Case("t", "zero", lambda: 1 / 0)
    assert battery.classify(zero, 5.0)[0] == "unclear"
    hang = battery.Case("t", "hang", lambda: __import__("time").sleep(5))
    assert battery.classify(hang, 0.2)[0] == "hang"
