"""Run archives (manifest with sha256 and format version) and the format-1 migration."""

import io
import json
import tarfile

import numpy as np
import pytest

from spil.io import save_json, save_npz
from spil.policy_search import PI2
from spil.policy_search._files import CorruptStateError
from spil.policy_search.archive import (
    ARCHIVE_FORMAT,
    archive_members,
    export_curves,
    extract_archive,
    read_manifest,
    write_archive,
)
from spil.policy_search.problems import ToyProblem
from spil.policy_search.runner import (
    CHECKPOINT_FORMAT,
    checkpoint_format,
    migrate_checkpoint,
    run_policy_search,
)
from spil.policy_search.sweep import Job, run_job
from spil.policy_search.toy import ToySequencingCost

PROBLEM = ToyProblem(T=30)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A small sweep directory: two finished jobs and one interrupted (checkpoint only)."""
    root = tmp_path_factory.mktemp("runs")
    for method, seed in (("pi2_best", 0), ("cma", 1)):
        assert "error" not in run_job(Job(method, seed, 20, PROBLEM, str(root)))
    # Things an archive must leave out.
    (root / PROBLEM.name / "cma" / "seed_1" / "sb3").mkdir()
    (root / PROBLEM.name / "cma" / "seed_1" / "sb3" / "model.zip").write_bytes(b"pickle")
    (root / PROBLEM.name / "cma" / "seed_0.stale-1").mkdir()
    (root / PROBLEM.name / "cma" / "seed_0.stale-1" / "curve.json").write_text("{}")
    return root


def test_archive_round_trip_restores_the_run_files_bit_for_bit(runs, tmp_path):
    manifest = write_archive(runs, tmp_path / "a.tar.gz")
    names = [f["path"] for f in manifest["files"]]
    assert names == archive_members(runs)
    assert not any(n.endswith((".zip", ".lock")) or ".stale-" in n for n in names)
    assert f"{PROBLEM.name}/cma/seed_1/checkpoint/log.jsonl" in names
    assert manifest["format"] == ARCHIVE_FORMAT
    assert read_manifest(tmp_path / "a.tar.gz") == manifest
    out = extract_archive(tmp_path / "a.tar.gz", tmp_path / "fresh", expected_manifest=manifest)
    assert out["written"] == sorted(names)
    for name in names:
        assert (tmp_path / "fresh" / name).read_bytes() == (runs / name).read_bytes()
    # Extracting again changes nothing; a resumed job on the copy extends bit-identically.
    again = extract_archive(tmp_path / "a.tar.gz", tmp_path / "fresh")
    assert again["written"] == [] and again["unchanged"] == sorted(names)
    longer = run_job(Job("pi2_best", 0, 30, PROBLEM, str(tmp_path / "fresh")))
    direct = run_job(Job("pi2_best", 0, 30, PROBLEM, str(tmp_path / "direct")))
    np.testing.assert_array_equal(longer["cost"], direct["cost"])


def _tamper(src, dst, edit):
    """Copy the archive ``src`` to ``dst`` with ``edit(name, data) -> (name, data) | None``."""
    with tarfile.open(src, "r:gz") as tin, tarfile.open(dst, "w:gz") as tout:
        for member in tin:
            data = tin.extractfile(member).read()
            got = edit(member.name, data)
            if got is None:
                continue
            name, data = got
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tout.addfile(info, io.BytesIO(data))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda n, d: (n, d[:-1] + b"]") if n.endswith("log.jsonl") else (n, d), "sha256"),
        (lambda n, d: None if n.endswith("curve.json") else (n, d), "missing"),
        (lambda n, d: ("../evil.json", d) if n.endswith("curve.json") else (n, d), "listed once"),
        (
            lambda n, d: (
                (n, json.dumps({**json.loads(d), "format": "x/9"}).encode())
                if n == "manifest.json"
                else (n, d)
            ),
            "manifest format",
        ),
    ],
)
def test_a_tampered_archive_is_refused_and_writes_nothing(runs, tmp_path, edit, match):
    write_archive(runs, tmp_path / "a.tar.gz")
    _tamper(tmp_path / "a.tar.gz", tmp_path / "bad.tar.gz", edit)
    with pytest.raises(CorruptStateError, match=match):
        extract_archive(tmp_path / "bad.tar.gz", tmp_path / "out")
    assert not (tmp_path / "evil.json").exists()
    assert [p for p in tmp_path.joinpath("out").rglob("*")] == []


def test_links_and_traversal_in_the_manifest_are_refused(runs, tmp_path):
    manifest = write_archive(runs, tmp_path / "a.tar.gz")
    bad = {**manifest, "files": [{**manifest["files"][0], "path": "../x.json"}]}
    data = json.dumps(bad).encode()
    with tarfile.open(tmp_path / "b.tar.gz", "w:gz") as tar:
        info = tarfile.TarInfo("manifest.json")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
        link = tarfile.TarInfo("x.json")
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(link)
    with pytest.raises(CorruptStateError, match="not a plain path"):
        extract_archive(tmp_path / "b.tar.gz", tmp_path / "out")
    with pytest.raises(CorruptStateError, match="differs from the expected"):
        extract_archive(tmp_path / "a.tar.gz", tmp_path / "out", expected_manifest=bad)
    (tmp_path / "c.tar.gz").write_bytes(b"not a tar")
    with pytest.raises(CorruptStateError, match="not a readable run archive"):
        extract_archive(tmp_path / "c.tar.gz", tmp_path / "out")


def test_extracting_over_other_results_is_refused(runs, tmp_path):
    write_archive(runs, tmp_path / "a.tar.gz")
    name = archive_members(runs)[0]
    (tmp_path / "out" / name).parent.mkdir(parents=True)
    (tmp_path / "out" / name).write_text("other")
    with pytest.raises(ValueError, match="differ from the archive"):
        extract_archive(tmp_path / "a.tar.gz", tmp_path / "out")
    assert (tmp_path / "out" / name).read_text() == "other"


def test_export_curves_holds_every_finished_job(runs, tmp_path):
    out = export_curves(runs, tmp_path / "curves.json")
    assert sorted(out["runs"]) == [f"{PROBLEM.name}/cma/seed_1", f"{PROBLEM.name}/pi2_best/seed_0"]
    curve = json.loads((runs / PROBLEM.name / "cma" / "seed_1" / "curve.json").read_text())
    assert out["runs"][f"{PROBLEM.name}/cma/seed_1"]["cost"] == curve["cost"]
    assert json.loads((tmp_path / "curves.json").read_text()) == out


def _write_format_1(directory, optimizer, result, seed):
    """What the format-1 runner wrote: the log inside the state .npz, no checksum."""
    arrays, meta = optimizer.get_state()
    npz = {f"opt__{k}": v for k, v in arrays.items()}
    npz.update(
        log__rollouts=result.rollouts,
        log__mean_cost=result.mean_cost,
        log__costs=result.costs,
        log__ess=result.ess,
        log__trace=result.trace,
        log__wall=result.wall_s,
        log__means=result.means,
    )
    name = f"state_{meta['iteration']:06d}.npz"
    save_npz(directory / name, **npz)
    save_json(
        directory / "checkpoint.json",
        {
            "format": "spil.policy_search/1",
            "config": optimizer.config(),
            "seed": seed,
            "iteration": meta["iteration"],
            "arrays_file": name,
            "optimizer_meta": meta,
            "probe_cost": result.probe_cost,
        },
    )


def test_a_format_1_checkpoint_migrates_and_resumes_bit_identically(tmp_path):
    cost = ToySequencingCost(T=30)

    def make():
        return PI2(np.zeros(35), 1e-2, weighting="range", exploration="diagonal", seed=3)

    reference = run_policy_search(make(), cost, 7, seed=2, progress=False)
    opt = make()
    partial = run_policy_search(opt, cost, 4, seed=2, progress=False)
    _write_format_1(tmp_path, opt, partial, 2)
    with pytest.raises(ValueError, match="migrate_checkpoint"):
        run_policy_search(make(), cost, 7, seed=2, checkpoint_dir=tmp_path, progress=False)
    assert migrate_checkpoint(tmp_path) is True
    assert migrate_checkpoint(tmp_path) is False  # already current
    assert checkpoint_format(tmp_path) == CHECKPOINT_FORMAT
    resumed = run_policy_search(make(), cost, 7, seed=2, checkpoint_dir=tmp_path, progress=False)
    assert resumed.resumed_from == 4
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.costs, reference.costs)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
