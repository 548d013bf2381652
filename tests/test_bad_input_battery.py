"""A seeded sample of scripts/bad_input_battery.py: no unclear crash, no silently wrong result,
no hang (the full battery is the script; the zip bomb is covered by test_imitation_io)."""

import importlib.util
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bad_input_battery.py"


def _battery():
    spec = importlib.util.spec_from_file_location("bad_input_battery", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_a_sample_of_the_battery_fails_clearly_or_answers_right():
    battery = _battery()
    report = battery.run(sample=150, seed=18, timeout=30.0, exclude=("zip_bomb",))
    assert report["n_cases_in_battery"] >= 1000
    totals = report["totals"]
    assert totals["unclear"] == totals["wrong"] == totals["hang"] == 0, report["problems"]
    assert totals["clear"] > 0 and totals["valid"] > 0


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
