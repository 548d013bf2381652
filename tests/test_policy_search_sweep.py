"""Seeds x methods sweeps on the toy cost: backends agree bit for bit, jobs resume/extend."""

import numpy as np
import pytest

from spil.policy_search.problems import ToyProblem
from spil.policy_search.sweep import Job, make_optimizer, read_curve, run_job, run_sweep

PROBLEM = ToyProblem(T=40)


def _jobs(root, n_rollouts=30):
    return [
        Job(m, s, n_rollouts, PROBLEM, str(root)) for m in ("pi2_thesis", "cma") for s in (0, 1)
    ]


def test_process_pool_equals_serial(tmp_path):
    serial = run_sweep(_jobs(tmp_path / "a"), backend="serial", progress=False)
    pooled = run_sweep(_jobs(tmp_path / "b"), backend="process", n_workers=2, progress=False)
    for a, b in zip(serial, pooled):
        assert "error" not in a and a["method"] == b["method"] and a["seed"] == b["seed"]
        np.testing.assert_array_equal(a["cost"], b["cost"])
    other = run_job(Job("pi2_thesis", 1, 30, PROBLEM, str(tmp_path / "a")))
    assert other["cost"][1:] != serial[0]["cost"][1:]  # seeds matter


def test_extending_a_job_equals_running_it_long(tmp_path):
    short = run_job(Job("pi2_best", 3, 20, PROBLEM, str(tmp_path / "x")))
    extended = run_job(Job("pi2_best", 3, 40, PROBLEM, str(tmp_path / "x")))
    direct = run_job(Job("pi2_best", 3, 40, PROBLEM, str(tmp_path / "y")))
    assert extended["cost"][: len(short["cost"])] == short["cost"]
    np.testing.assert_array_equal(extended["cost"], direct["cost"])
    np.testing.assert_array_equal(extended["final_theta"], direct["final_theta"])
    # A finished job is not re-run.
    again = run_job(Job("pi2_best", 3, 40, PROBLEM, str(tmp_path / "x")))
    assert again == read_curve(tmp_path / "x" / PROBLEM.name / "pi2_best" / "seed_3")


def test_partial_curve_is_readable_from_the_checkpoint(tmp_path):
    from spil.policy_search.runner import run_policy_search

    job = Job("pi2_thesis", 0, 50, PROBLEM, str(tmp_path))
    opt = make_optimizer("pi2_thesis", PROBLEM, 0)
    run_policy_search(
        opt,
        PROBLEM.make_rollout(),
        4,
        seed=0,
        checkpoint_dir=job.directory / "checkpoint",
        progress=False,
    )
    curve = read_curve(job.directory)
    assert curve["complete"] is False and curve["rollouts"] == [0, 5, 10, 15, 20]


def test_errors_are_returned_and_bad_sweeps_refused(tmp_path):
    res = run_job(Job("pi2_thesis", 0, 7, PROBLEM, str(tmp_path)))  # 7 is not a multiple of 5
    assert "not a multiple" in res["error"]
    res = run_job(Job("ppo", 0, 10, PROBLEM, str(tmp_path)))
    assert "needs an env" in res["error"]
    jobs = [Job("cma", 0, 10, PROBLEM, str(tmp_path))] * 2
    with pytest.raises(ValueError, match="share a directory"):
        run_sweep(jobs, backend="serial", progress=False)
    with pytest.raises(ValueError, match="backend"):
        run_sweep([], backend="dask")
    skipped = run_sweep(_jobs(tmp_path / "late"), backend="process", deadline=0.0, progress=False)
    assert all(r.get("skipped") for r in skipped)


def test_stale_runs_are_moved_aside_and_redone(tmp_path):
    old = run_job(Job("cma", 0, 10, ToyProblem(T=40, seed=0, name="p"), str(tmp_path)))
    new_problem = ToyProblem(T=40, seed=1, name="p")  # same directory, different cost
    new = run_job(Job("cma", 0, 10, new_problem, str(tmp_path)))
    assert new["cost"][0] != old["cost"][0]
    assert len(list((tmp_path / "p" / "cma").glob("seed_0.stale-*"))) == 1


def test_a_url_root_runs_in_scratch_and_resumes_from_the_shared_copy(tmp_path, monkeypatch):
    pytest.importorskip("fsspec")
    import fsspec

    monkeypatch.setenv("SPIL_SCRATCH", str(tmp_path / "scratch"))
    (tmp_path / "scratch").mkdir()
    url = "memory://spil-test-runs"
    short = run_job(Job("pi2_zero", 2, 20, PROBLEM, url))
    assert short["location"] == f"{url}/{PROBLEM.name}/pi2_zero/seed_2"
    fs = fsspec.filesystem("memory")
    names = sorted(p.rsplit("/", 1)[1] for p in fs.find(f"/spil-test-runs/{PROBLEM.name}"))
    assert names == ["checkpoint.json", "curve.json", "log.jsonl", "state_000004.npz"]
    assert list((tmp_path / "scratch").iterdir()) == []  # the scratch copy is gone
    extended = run_job(Job("pi2_zero", 2, 40, PROBLEM, url))  # continues the shared copy
    direct = run_job(Job("pi2_zero", 2, 40, PROBLEM, str(tmp_path / "direct")))
    assert extended["cost"][:5] == short["cost"]
    np.testing.assert_array_equal(extended["cost"], direct["cost"])
    names = sorted(p.rsplit("/", 1)[1] for p in fs.find(f"/spil-test-runs/{PROBLEM.name}"))
    assert names == ["checkpoint.json", "curve.json", "log.jsonl", "state_000008.npz"]
    fs.rm("/spil-test-runs", recursive=True)


def test_bad_cluster_options_are_refused_before_anything_runs(tmp_path):
    jobs = _jobs(tmp_path)
    with pytest.raises(ValueError, match="resources"):
        run_sweep(jobs, backend="ray", resources={"cma": {"cpus": 1}}, progress=False)
    with pytest.raises(TypeError, match="runtime_env"):
        run_sweep(jobs, backend="ray", runtime_env="env", progress=False)
    with pytest.raises(ValueError, match="max_retries"):
        run_sweep(jobs, backend="serial", max_retries=-1, progress=False)
    assert not any(tmp_path.iterdir())


def test_a_torn_log_of_a_killed_job_reads_as_no_progress_and_the_job_runs(tmp_path):
    job = Job("pi2_thesis", 0, 10, PROBLEM, str(tmp_path))
    (job.directory / "checkpoint").mkdir(parents=True)
    (job.directory / "checkpoint" / "log.jsonl").write_bytes(b'{"format": "spil.po')
    assert read_curve(job.directory) is None
    assert run_job(job)["rollouts"] == [0, 5, 10]
