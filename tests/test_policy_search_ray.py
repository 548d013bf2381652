"""Sweeps on a real multi-process Ray cluster: a head node and a worker node started by the
test on this machine (``ray start --node-ip-address=127.0.0.1``, own ports and temp dir),
torn down by their process groups. Skipped without ray. About 2 minutes on the 2-core
machine (node start-up and Tune's own start-up take most of it).

Loopback: the nodes are started on 127.0.0.1, but Ray 2.x resolves a loopback address to
the machine's outward IP for multi-node clusters (a worker node refuses Ray's loopback-only
mode) and its gRPC servers listen on all interfaces; nothing is reachable beyond what the
machine's own firewall allows.

Token authentication: Ray 2.61 starts every cluster with ``RAY_AUTH_MODE=token`` and refuses
a node without a token.
The fixture generates one token per cluster and hands it, through ``RAY_AUTH_TOKEN``, to both
nodes and to this driver, as the docs' cluster recipe tells users to do."""

import dataclasses
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from spil.policy_search.problems import ToyProblem  # noqa: E402
from spil.policy_search.sweep import Job, read_curve, run_sweep  # noqa: E402

PROBLEM = ToyProblem(T=30)
ENV = {"OPENBLAS_NUM_THREADS": "1"}


def _free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _node_args(ports, worker_ports):
    return [
        "--node-ip-address=127.0.0.1",
        f"--node-manager-port={ports[0]}",
        f"--object-manager-port={ports[1]}",
        f"--dashboard-agent-listen-port={ports[2]}",
        f"--dashboard-agent-grpc-port={ports[3]}",
        f"--metrics-export-port={ports[4]}",
        f"--runtime-env-agent-port={ports[5]}",
        f"--worker-port-list={','.join(map(str, worker_ports))}",
        "--num-cpus=1",
        "--disable-usage-stats",
        "--block",
    ]


def _start(args, temp_dir, auth_env):
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **ENV, **auth_env}
    return subprocess.Popen(
        [sys.executable, "-m", "ray.scripts.scripts", "start", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: torn down by id, nothing else
        env=env,
        cwd=temp_dir,
    )


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _check_alive(procs):
    """A node whose ``ray start --block`` exited is a failure now, not a later hang."""
    for proc in procs:
        if proc.poll() is not None:
            raise RuntimeError(f"a Ray node exited with status {proc.returncode}: {proc.args}")


def _wait_until_listening(proc, port, timeout=120.0):
    """Wait for the head's GCS port to accept connections (``ray.init`` would block)."""
    deadline = time.monotonic() + timeout
    while True:
        _check_alive([proc])
        with socket.socket() as sock:
            sock.settimeout(1.0)
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        if time.monotonic() > deadline:
            raise TimeoutError(f"the Ray head did not listen on port {port} in {timeout:.0f} s")
        time.sleep(0.5)


@pytest.fixture(scope="module")
def cluster():
    # One token for this cluster, on every node and in the driver (this process).
    auth_env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    saved_env = {key: os.environ.get(key) for key in auth_env}
    os.environ.update(auth_env)
    temp_dir = tempfile.mkdtemp(prefix="r", dir="/tmp")  # short: Ray's socket paths
    ports = _free_ports(2 + 2 * 6 + 2 * 8)
    gcs = ports[0]
    head_ports, worker_ports = ports[2:8], ports[8:14]
    # No Ray Client server: it needs ray[client], and the sweep connects to the GCS directly.
    head = _start(
        [
            "--head",
            f"--port={gcs}",
            "--include-dashboard=false",
            f"--temp-dir={temp_dir}",
            '--resources={"head": 1}',
            *_node_args(head_ports, ports[14:22]),
        ],
        temp_dir,
        auth_env,
    )
    procs = [head]
    try:
        address = f"127.0.0.1:{gcs}"
        _wait_until_listening(head, gcs)
        worker = _start(
            [
                f"--address={address}",
                '--resources={"worker": 1}',
                *_node_args(worker_ports, ports[22:30]),
            ],
            temp_dir,
            auth_env,
        )
        procs.append(worker)
        deadline = time.monotonic() + 120
        while True:
            _check_alive(procs)
            try:
                ray.init(address=address, log_to_driver=False)
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1)
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            assert time.monotonic() < deadline, "the worker node did not join"
            time.sleep(0.5)
        yield address
    finally:
        ray.shutdown()
        for proc in reversed(procs):
            _stop(proc)
        shutil.rmtree(temp_dir, ignore_errors=True)
        for key, value in saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def test_a_sweep_on_two_nodes_through_shared_storage_matches_serial(cluster, tmp_path):
    shared = f"file://{tmp_path / 'shared'}"  # what every node reaches (an fsspec URL)
    jobs = [Job(m, s, 20, PROBLEM, shared) for m in ("pi2_zero", "cma") for s in (0, 1)]
    serial = [dataclasses.replace(j, root=str(tmp_path / "serial")) for j in jobs]
    # Custom resources pin the methods to nodes: PI^BB runs on the worker node only.
    resources = {"pi2_zero": {"resources": {"worker": 0.5}}, "cma": {"resources": {"head": 0.5}}}
    remote = run_sweep(
        jobs,
        backend="ray",
        progress=False,
        runtime_env={"env_vars": ENV},
        resources=resources,
    )
    local = run_sweep(serial, backend="serial", progress=False)
    for a, b, job in zip(remote, local, jobs):
        assert "error" not in a, a.get("traceback")
        np.testing.assert_array_equal(a["cost"], b["cost"])
        assert a["location"] == job.location
        on_disk = read_curve(tmp_path / "shared" / PROBLEM.name / job.method / f"seed_{job.seed}")
        assert on_disk["complete"] and on_disk["cost"] == a["cost"]
    names = sorted(
        p.name for p in (tmp_path / "shared" / PROBLEM.name / "pi2_zero" / "seed_0").rglob("*")
    )
    assert names == ["checkpoint", "checkpoint.json", "curve.json", "log.jsonl", "state_000004.npz"]
    # A deadline in the past starts nothing on Ray either.
    skipped = run_sweep(jobs, backend="ray", deadline=0.0, progress=False)
    assert all(r.get("skipped") for r in skipped)


@dataclasses.dataclass(frozen=True)
class _CrashingProblem(ToyProblem):
    """A problem whose rollout kills the worker process, on every attempt."""

    name: str = "crashing"

    def make_rollout(self):
        def rollout(theta, seed):
            os._exit(3)

        return rollout


def test_a_job_that_kills_its_worker_every_time_fails_alone(cluster, tmp_path):
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    jobs = [
        Job("cma", 0, 10, _CrashingProblem(T=30), str(tmp_path)),
        Job("pi2_thesis", 0, 10, PROBLEM, str(tmp_path)),
    ]
    results = run_sweep(jobs, backend="ray", max_retries=1, n_workers=2, progress=False)
    assert results[0]["error"].startswith("WorkerCrashedError")
    assert "error" not in results[1] and results[1]["rollouts"][-1] == 10


RANGE_FIXED = {"weighting": {"kind": "range", "eliteness": 10.0}, "exploration": {"kind": "fixed"}}


def _tune(variants, tmp_path, **options):
    """``tune_variants`` of ``variants`` on PROBLEM, seed 0, 30 rollouts, under ``tmp_path``."""
    from spil.policy_search.tune import tune_variants

    return tune_variants(
        variants,
        PROBLEM,
        [0],
        30,
        str(tmp_path / "tune_runs"),
        storage_path=str(tmp_path / "tune_state"),
        **options,
    )


def test_ray_tune_asha_full_length_trials_match_run_sweep(cluster, tmp_path):
    pytest.importorskip("ray.tune")
    from spil.policy_search.tune import variant_jobs

    variants = {
        "range_fixed": RANGE_FIXED,
        "exp_fixed": {
            "weighting": {"kind": "exponential", "temperature": 0.3},
            "exploration": {"kind": "fixed"},
        },
    }
    got = _tune(variants, tmp_path, grace_updates=6)  # = the full length: none is stopped
    jobs = variant_jobs(variants, PROBLEM, [0], 30, str(tmp_path / "sweep_runs"))
    swept = run_sweep(jobs, backend="serial", progress=False)
    for job, curve in zip(jobs, swept):
        trial = got[job.label][0]
        assert trial["complete"] and trial["rollouts"][-1] == 30
        assert trial["cost"] == curve["cost"] and trial["final_theta"] == curve["final_theta"]


def test_ray_tune_asha_stops_a_losing_trial(cluster, tmp_path):
    # One trial at a time: "good" runs first and sets every rung; "bad" (uniform weights of
    # samples with standard deviation 10) is far worse at its first rung, so ASHA stops it
    # there, and its curve, read back from its checkpoint, is incomplete.
    pytest.importorskip("ray.tune")
    variants = {
        "good": RANGE_FIXED,
        "bad": {
            "covariance": 1e2,
            "weighting": {"kind": "exponential", "temperature": 1e9},
            "exploration": {"kind": "fixed"},
        },
    }
    got = _tune(variants, tmp_path, grace_updates=1, reduction_factor=2.0, max_concurrent_trials=1)
    good, bad = got["good"][0], got["bad"][0]
    assert good["complete"] and good["rollouts"][-1] == 30
    assert not bad["complete"] and 0 < bad["rollouts"][-1] < 30
    assert bad["cost"][-1] > good["cost"][-1]
