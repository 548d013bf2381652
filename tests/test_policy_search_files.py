"""Run directories are safe: confined pointers, one run per directory, checksummed state,
leftovers of a killed run cleaned up, checkpoint schedule with bit-identical resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from spil.io import load_json, load_npz, save_json, save_npz
from spil.policy_search import CMAES, PI2
from spil.policy_search._files import (
    CorruptStateError,
    DirectoryLock,
    RunDirectoryBusy,
    confined_file,
    remove_orphans,
)
from spil.policy_search.runner import CHECKPOINT_FORMAT, read_log, run_policy_search
from spil.policy_search.toy import Quadratic, ToySequencingCost

COST = ToySequencingCost(T=30)


def _pi2():
    return PI2(np.zeros(35), 1e-2, weighting="range", exploration="diagonal", seed=3)


def _run(directory, n_updates=4, make=_pi2, **kw):
    return run_policy_search(
        make(), COST, n_updates, seed=1, checkpoint_dir=directory, progress=False, **kw
    )


def _pointer(directory):
    return load_json(Path(directory) / "checkpoint.json")


@pytest.mark.parametrize(
    "name", ["../victim.npz", "/tmp/victim.npz", "sub/x.npz", "", ".hidden", 3, None, ".."]
)
def test_a_pointer_outside_its_directory_is_refused_and_nothing_is_touched(tmp_path, name):
    ckpt = tmp_path / "ckpt"
    _run(ckpt, 2)
    victim = tmp_path / "victim.npz"
    save_npz(victim, x=np.ones(3))
    pointer = _pointer(ckpt)
    pointer["arrays_file"] = name
    save_json(ckpt / "checkpoint.json", pointer)
    with pytest.raises(ValueError, match="arrays_file|checksum"):
        _run(ckpt, 3)
    assert victim.exists() and load_npz(victim)["x"].tolist() == [1.0, 1.0, 1.0]


def test_confined_file_rejects_symlinks_out_of_the_directory(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "link.npz").symlink_to(tmp_path / "outside.npz")
    with pytest.raises(ValueError, match="plain file name inside"):
        confined_file(tmp_path / "d", "link.npz", "arrays_file")
    assert confined_file(tmp_path / "d", "state_000001.npz", "x") == tmp_path / "d" / (
        "state_000001.npz"
    )


@pytest.mark.parametrize("field", ["mean", "covariance", "told_costs", "rng", "log", "iteration"])
def test_a_modified_state_is_refused_not_resumed(tmp_path, field):
    make = (lambda: CMAES(np.zeros(35), seed=2)) if field == "told_costs" else _pi2
    _run(tmp_path, 3, make=make, checkpoint_every=1)
    pointer = _pointer(tmp_path)
    state = tmp_path / pointer["arrays_file"]
    if field in ("mean", "covariance", "told_costs"):
        arrays = load_npz(state)
        arrays[field] = arrays[field] * (1 + 1e-12) + 1e-12  # the slightest change
        save_npz(state, **arrays)
    elif field == "rng":
        pointer["optimizer_meta"]["rng_state"]["state"]["state"] = {"__int__": "12345"}
        save_json(tmp_path / "checkpoint.json", pointer)
    elif field == "iteration":
        pointer["iteration"] = 2
        save_json(tmp_path / "checkpoint.json", pointer)
    else:
        text = (tmp_path / "log.jsonl").read_bytes()
        (tmp_path / "log.jsonl").write_bytes(text.replace(b'"rollouts": 5', b'"rollouts": 6'))
    with pytest.raises(CorruptStateError, match="sha256|checksum"):
        _run(tmp_path, 5, make=make)


def test_a_second_run_in_the_same_directory_fails_at_once(tmp_path, held_elsewhere):
    with held_elsewhere(tmp_path) as pid:
        with pytest.raises(RunDirectoryBusy, match=f"pid {pid}"):
            _run(tmp_path, 2)
    _run(tmp_path, 2)  # the lock dies with its holder
    with DirectoryLock(tmp_path):  # re-entrant within one process (a CLI around the runner)
        _run(tmp_path, 3)
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())


_WORKER = """
import sys, time, numpy as np
from spil.policy_search import PI2
from spil.policy_search.runner import run_policy_search
from spil.policy_search.toy import ToySequencingCost
cost = ToySequencingCost(T=30)
def slow(theta, seed):
    time.sleep(float(sys.argv[2]))
    return cost(theta, seed)
opt = PI2(np.zeros(35), 1e-2, weighting="range", exploration="diagonal", seed=3)
try:
    run_policy_search(opt, slow, int(sys.argv[3]), seed=1, checkpoint_dir=sys.argv[1],
                      checkpoint_every=1, progress=False)
except Exception as exc:
    print(type(exc).__name__, exc)
    sys.exit(3)
"""


def _start(directory, sleep, n_updates):
    return subprocess.Popen(
        [sys.executable, "-c", _WORKER, str(directory), str(sleep), str(n_updates)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_two_processes_on_one_directory_one_runs_the_other_is_refused(tmp_path):
    first = _start(tmp_path, 0.02, 30)
    deadline = time.monotonic() + 60
    while not (tmp_path / "checkpoint.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    second = _start(tmp_path, 0.0, 30)
    out2, _ = second.communicate(timeout=60)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert second.returncode == 3 and out2.startswith("RunDirectoryBusy")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [".lock", "checkpoint.json", "log.jsonl", "state_000030.npz"]


def test_kill_9_leaves_nothing_behind_after_the_next_start_and_resumes_bit_identically(
    tmp_path,
):
    reference = run_policy_search(_pi2(), COST, 12, seed=1, progress=False)
    proc = _start(tmp_path, 0.01, 12)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if (tmp_path / "checkpoint.json").exists() and _pointer(tmp_path)["iteration"] >= 3:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    # What a kill at the worst instants leaves: a half-written temp file of an atomic write,
    # a state file written before its pointer, and a torn last log line.
    (tmp_path / ".state_000099.npz.abc123.tmp").write_bytes(b"half")
    (tmp_path / ".checkpoint.json.xyz.tmp").write_bytes(b"{")
    save_npz(tmp_path / "state_000099.npz", mean=np.zeros(35))
    with open(tmp_path / "log.jsonl", "ab") as fh:
        fh.write(b'{"rollouts": 99')
    resumed = run_policy_search(_pi2(), COST, 12, seed=1, checkpoint_dir=tmp_path, progress=False)
    assert resumed.resumed_from >= 3
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.costs, reference.costs)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [".lock", "checkpoint.json", "log.jsonl", "state_000012.npz"]
    np.testing.assert_array_equal(read_log(tmp_path)["mean_cost"], reference.mean_cost)


def test_leftovers_of_a_run_killed_before_its_first_checkpoint_are_removed(tmp_path):
    (tmp_path / "log.jsonl").write_bytes(b'{"format": "x"}\n')
    save_npz(tmp_path / "state_000000.npz", mean=np.zeros(3))
    (tmp_path / ".log.jsonl.1.tmp").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("mine")  # not ours: kept
    _run(tmp_path, 1)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [".lock", "checkpoint.json", "log.jsonl", "notes.txt", "state_000001.npz"]
    assert remove_orphans(tmp_path / "missing") == []


@pytest.mark.parametrize(
    ("every", "seconds", "crash_at", "expected_saves"),
    [
        (1, None, 14, [1, 2, 3, 4, 5, 6]),
        (4, None, 23, [4, 6]),
        (None, None, 9, [6]),
        (None, 0.0, 31, [1, 2, 3, 4, 5, 6]),
    ],
)
def test_checkpoint_schedule_and_bit_identical_resume(
    tmp_path, monkeypatch, every, seconds, crash_at, expected_saves, crash_on_call
):
    """Saves every ``every`` updates (or each time ``seconds`` passed) and after the last;
    a crash anywhere resumes to the uninterrupted result."""
    import spil.policy_search.runner as runner

    n_updates = 6
    reference = run_policy_search(_pi2(), COST, n_updates, seed=1, progress=False)
    saves = []
    real = runner._save_checkpoint

    def counting(directory, optimizer, seed, log):
        saves.append(optimizer.iteration_)
        return real(directory, optimizer, seed, log)

    monkeypatch.setattr(runner, "_save_checkpoint", counting)
    _run(tmp_path / "full", n_updates, checkpoint_every=every, checkpoint_seconds=seconds)
    assert saves == expected_saves
    saves.clear()
    _run(tmp_path / "full", n_updates)  # nothing left to do: nothing rewritten
    assert saves == []
    _run(tmp_path / "zero", 0)  # a fresh run of 0 updates commits its initial state
    assert saves == [0]
    monkeypatch.undo()

    crashing = crash_on_call(COST, crash_at, KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        run_policy_search(
            _pi2(),
            crashing,
            n_updates,
            seed=1,
            checkpoint_dir=tmp_path / "crash",
            checkpoint_every=every,
            checkpoint_seconds=seconds,
            progress=False,
        )
    resumed = _run(tmp_path / "crash", n_updates)
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    np.testing.assert_array_equal(resumed.costs, reference.costs)
    np.testing.assert_array_equal(resumed.ess, reference.ess)


def test_the_log_is_strict_json_and_encodes_non_finite_costs(tmp_path):
    def flaky(theta, seed):
        return float("nan") if seed % 3 == 0 else Quadratic(np.ones(3))(theta, seed)

    opt = PI2(np.zeros(3), seed=0, weighting="range")
    first = run_policy_search(opt, flaky, 6, checkpoint_dir=tmp_path, progress=False)
    for line in (tmp_path / "log.jsonl").read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    assert np.isnan(first.costs).any()
    again = read_log(tmp_path)
    np.testing.assert_array_equal(again["costs"], first.costs)
    assert _pointer(tmp_path)["format"] == CHECKPOINT_FORMAT


def test_an_old_format_checkpoint_is_refused_with_a_clear_message(tmp_path):
    save_json(tmp_path / "checkpoint.json", {"format": "spil.policy_search/1"})
    with pytest.raises(ValueError, match="not a spil.policy_search/2 checkpoint"):
        _run(tmp_path, 1)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"checkpoint_every": 0}, ValueError, "checkpoint_every"),
        ({"checkpoint_every": 1.5}, TypeError, "checkpoint_every"),
        ({"checkpoint_seconds": -1.0}, ValueError, "checkpoint_seconds"),
        ({"checkpoint_seconds": "10"}, TypeError, "checkpoint_seconds"),
    ],
)
def test_bad_schedules_are_refused(tmp_path, kwargs, error, match):
    with pytest.raises(error, match=match):
        _run(tmp_path, 1, **kwargs)


def test_an_object_without_the_protocol_is_refused():
    class Half:
        def ask(self):
            return np.zeros((2, 2))

    with pytest.raises(TypeError, match="ask/tell protocol.*lacks n_samples"):
        run_policy_search(Half(), COST, 1, progress=False)
    assert CMAES(np.zeros(4), popsize=6).n_samples == 6


def test_hooks_see_every_update_and_checkpoint_and_a_raising_hook_stops_resumably(tmp_path):
    reference = run_policy_search(_pi2(), COST, 6, seed=1, progress=False)
    seen, committed = [], []

    class Stop(Exception):
        pass

    def on_update(iteration, rollouts, cost):
        seen.append((iteration, rollouts, cost))
        if iteration == 3:
            raise Stop  # e.g. ASHA stopping a trial

    with pytest.raises(Stop):
        _run(tmp_path, 6, checkpoint_every=2, on_update=on_update, on_checkpoint=committed.append)
    assert [s[:2] for s in seen] == [(1, 5), (2, 10), (3, 15)]
    assert [s[2] for s in seen] == reference.mean_cost[1:4].tolist()
    assert committed == [tmp_path]  # after update 2
    resumed = _run(tmp_path, 6)
    assert resumed.resumed_from == 2
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)


@pytest.mark.parametrize("plant", ["symlink", "dangling", "hardlink", "other_file", "directory"])
def test_a_planted_lock_is_refused_and_nothing_outside_is_written(tmp_path, plant):
    """``ln -s ../victim D/.lock`` (and its variants) must not truncate or write the victim."""
    run_dir = tmp_path / "D"
    run_dir.mkdir()
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    lock = run_dir / ".lock"
    if plant == "symlink":
        lock.symlink_to(Path("..") / "victim")
    elif plant == "dangling":
        lock.symlink_to(tmp_path / "not_there")
    elif plant == "hardlink":
        os.link(victim, lock)
    elif plant == "other_file":
        lock.write_text("not a pid\n")
    else:
        lock.mkdir()
    with pytest.raises(RunDirectoryBusy, match="not a lock file"):
        _run(run_dir, 1)
    assert victim.read_text() == "precious\n"
    assert not (tmp_path / "not_there").exists()
    assert not (run_dir / "checkpoint.json").exists()


def test_the_lock_of_a_finished_or_killed_run_is_taken_over(tmp_path, held_elsewhere):
    with held_elsewhere(tmp_path) as pid:  # the holder is killed with SIGKILL on exit
        assert (tmp_path / ".lock").read_text().strip() == str(pid)
    assert (tmp_path / ".lock").read_text().strip() == str(pid)  # stale: its pid stays
    _run(tmp_path, 1)
    assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())
    (tmp_path / ".lock").write_bytes(b"")  # created, killed before its pid was written
    _run(tmp_path, 2)


def test_a_second_thread_is_refused_like_a_second_process(tmp_path):
    import threading

    entered, release = threading.Event(), threading.Event()
    outcome = {}

    def holder():
        with DirectoryLock(tmp_path):
            with DirectoryLock(tmp_path):  # nested in the same thread: fine
                entered.set()
                release.wait(30)

    def intruder():
        try:
            with DirectoryLock(tmp_path):
                outcome["intruder"] = "entered"
        except RunDirectoryBusy as exc:
            outcome["intruder"] = str(exc)

    first = threading.Thread(target=holder)
    first.start()
    assert entered.wait(30)
    second = threading.Thread(target=intruder)
    second.start()
    second.join(30)
    release.set()
    first.join(30)
    assert "another thread of this process" in outcome["intruder"]
    with DirectoryLock(tmp_path):  # released by the holder: free again
        pass


def test_two_threads_running_on_one_directory_one_runs_the_other_is_refused(tmp_path):
    import threading

    reference = run_policy_search(_pi2(), COST, 3, seed=1, progress=False)
    started = threading.Event()
    results, errors = [], []

    def slow(theta, seed):
        started.set()
        time.sleep(0.01)
        return COST(theta, seed)

    def worker(rollout):
        try:
            results.append(
                run_policy_search(
                    _pi2(), rollout, 3, seed=1, checkpoint_dir=tmp_path, progress=False
                )
            )
        except RunDirectoryBusy as exc:
            errors.append(exc)

    first = threading.Thread(target=worker, args=(slow,))
    first.start()
    assert started.wait(30)
    second = threading.Thread(target=worker, args=(COST,))
    second.start()
    second.join(60)
    first.join(60)
    assert len(results) == 1 and len(errors) == 1
    np.testing.assert_array_equal(results[0].mean, reference.mean)
    resumed = _run(tmp_path, 3)  # the committed checkpoint is whole and of the same run
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
