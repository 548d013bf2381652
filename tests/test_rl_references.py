"""scripts/benchmark_rl.py --references-only: the part files, the format-1 assembly, the
target check, and its errors (one tiny run of a family id, the rest on hand-made parts).

Budget: a few seconds (one 2-episode run of one level's prior).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

from experiments import rl_references as refs  # noqa: E402


def _part(env_id, level, **rates):
    record = {"env_id": env_id, "family": "pose/writing", "level": level, "episodes": 50}
    for name in ("prior", "random", "constant", "oracle"):
        record[name] = {"success_rate": rates.get(name, 0.0), "return": -1.0}
    return record


def test_parts_assemble_into_format_1_and_misses_name_the_broken_targets(tmp_path):
    from spil.io import save_json

    save_json(
        tmp_path / refs.part_name("spil/A-v0", "easy"), _part("spil/A-v0", "easy", oracle=1.0)
    )
    save_json(
        tmp_path / refs.part_name("spil/A-v0", "hard"),
        _part("spil/A-v0", "hard", oracle=0.88, constant=0.31, prior=0.2),
    )
    out = refs.assemble(tmp_path)
    assert out["format"] == 1
    assert set(out["envs"]) == {"spil/A-v0:easy", "spil/A-v0:hard"}
    missed = refs.misses(out)
    assert len(missed) == 2  # the prior's 20% is allowed, the others are not
    assert any("constant 31%" in m for m in missed) and any("oracle 88%" in m for m in missed)
    (tmp_path / "junk.json").write_text(json.dumps({"x": 1}))
    with pytest.raises(ValueError, match="not a references part file"):
        refs.assemble(tmp_path)


def test_unknown_ids_and_episode_counts_are_refused():
    with pytest.raises(ValueError, match="are not family ids"):
        refs.entries(["spil/KukaWritingVariedDense-v0"])
    entry = refs.entries(["spil/KukaWritingPoseDense-v0"])[0]
    with pytest.raises(ValueError, match="episodes must lie in"):
        refs.evaluate_entry(entry, 0)


def test_a_short_run_writes_its_part(tmp_path):
    entry = refs.entries(["spil/KukaWritingPoseDense-v0"])[1]
    record = refs.evaluate_entry(entry, 2, references=["prior"])
    assert record["level"] == entry.level == "medium"
    assert record["episodes"] == 2 and record["seeds"] == [3_000_000, 3_000_001]
    assert 0.0 <= record["prior"]["success_rate"] <= 1.0
    assert record["prior"]["return"] < 0.0


def test_the_cli_refuses_a_non_family_id(capsys):
    import benchmark_rl

    with pytest.raises(SystemExit):
        benchmark_rl.main(["--references-only", "--ids", "spil/KukaWritingVariedDense-v0"])
    assert "are not family ids" in capsys.readouterr().err
