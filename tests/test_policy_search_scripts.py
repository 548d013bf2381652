"""The CLIs: train_pi2 (resume/extend), compare_policy_search (JSON schema), --help texts."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_train_pi2_resumes_and_extends(tmp_path):
    train = _load("train_pi2")
    args = [
        "--env",
        "toy",
        "--weighting",
        "range",
        "--exploration",
        "block",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    short = train.main(args + ["--budget", "20"])
    assert short["exploration"] == {"covariance": 1e-2, "source": "thesis"}
    with pytest.raises(SystemExit, match="--resume to continue it, --fresh"):
        train.main(args + ["--budget", "40"])  # an --out holding a run needs a flag
    longer = train.main(args + ["--budget", "40", "--resume"])
    assert longer["curve"]["mean_cost"][:5] == short["curve"]["mean_cost"]
    assert longer["curve"]["resumed_from"] == 4
    assert longer["final_cost"] < longer["plain_cost"]
    assert longer["reduction"] == pytest.approx(
        (longer["plain_cost"] - longer["final_cost"]) / longer["plain_cost"]
    )
    assert (tmp_path / "learning_curve.png").stat().st_size > 0
    from spil.io import load_npz

    theta = load_npz(tmp_path / "theta.npz")["theta"]
    assert theta.shape == (5, 7)
    from spil.policy_search.toy import ToySequencingCost

    assert longer["final_cost"] == ToySequencingCost()(theta.ravel(), 0)  # of the saved file
    (tmp_path / ".theta.npz.x1y2.tmp").write_bytes(b"half")  # left by a kill mid-write
    again = train.main(args + ["--budget", "20", "--fresh"])  # starts over: the short run
    assert not (tmp_path / ".theta.npz.x1y2.tmp").exists()
    assert again["curve"]["mean_cost"] == short["curve"]["mean_cost"]
    assert again["curve"]["resumed_from"] == 0
    with pytest.raises(SystemExit):
        train.main(args + ["--budget", "42", "--resume"])
    with pytest.raises(SystemExit):
        train.main(args + ["--resume", "--fresh"])
    with pytest.raises(SystemExit):
        train.main(args + ["--covariance", "-1"])


@pytest.mark.parametrize(
    ("plain", "final", "want"),
    [(-7612.0, 91206.0, -12.98187), (100.0, 25.0, 0.75), (-100.0, -150.0, 0.5), (5.0, 6.0, -0.2)],
)
def test_reduction_has_the_sign_of_the_improvement(plain, final, want):
    train = _load("train_pi2")
    assert train.reduction(plain, final) == pytest.approx(want, rel=1e-5)
    assert train.reduction(0.0, 1.0) is None
    text = train.report(
        {
            "algo": "pi2",
            "env": "e",
            "plain_cost": plain,
            "final_cost": final,
            "reduction": train.reduction(plain, final),
            "budget": 5,
            "out_dir": "o",
        }
    )
    assert ("(-" if want > 0 else "(+") in text


def test_calibrated_exploration_backs_off_until_samples_stay_near_the_plain_cost():
    from spil.policy_search.problems import calibrate_exploration

    def cost(theta, seed):  # J(0) = -100; a std-s perturbation adds ~ 35 * (s / 0.004)^2
        return -100.0 + float(np.sum((theta / 0.004) ** 2))

    got = calibrate_exploration(cost, (5, 7))
    # 0.1, 0.03 and 0.01 push the median far above -75; 0.003 adds ~ 20 (median < -75).
    assert got["std"] == 0.003 and got["covariance"] == pytest.approx(0.003**2)
    assert got["rollouts"] == 1 + 3 * 4 and got["plain_cost"] == -100.0
    assert all(np.median(c) > -75 for k, c in got["probes"].items() if float(k) > 0.003)
    assert np.median(got["probes"]["0.003"]) <= -75
    flat = calibrate_exploration(lambda t, s: 1.0, (2, 3))
    assert flat["std"] == 0.1 and flat["rollouts"] == 4
    wrecked = calibrate_exploration(lambda t, s: 1e9 if np.any(t) else 1.0, (2, 3))
    assert wrecked["std"] == 0.001  # none passes: the smallest candidate
    with pytest.raises(ValueError, match="tolerance"):
        calibrate_exploration(cost, (2,), tolerance=0.0)


# the toy comparison's grid: two budgets (10 and 100 rollouts) and two seeds
TOY_GRID = ["--env", "toy", "--methods", "pi2_thesis,pi2_best,cma", "--budget-scale", "0.1"]
TOY_GRID += ["--max-budget", "1000", "--seeds", "2"]


def test_compare_writes_the_documented_schema(tmp_path, monkeypatch, capsys):
    compare = _load("compare_policy_search")
    out = compare.main(
        [
            *TOY_GRID,
            "--backend",
            "serial",
            "--no-progress",
            "--json",
            str(tmp_path / "c.json"),
            "--out",
            str(tmp_path),
            "--runs-dir",
            str(tmp_path / "runs"),
            "--write-archive",
            str(tmp_path / "runs.tar.gz"),
        ]
    )
    manifest = json.loads((tmp_path / "runs_manifest.json").read_text())
    assert manifest["format"] == "spil.policy_search.archive/1" and manifest["files"]
    curves = json.loads((tmp_path / "runs_curves.json").read_text())["runs"]
    assert len([k for k in curves if "/cma/" in k]) == 2
    on_disk = json.loads((tmp_path / "c.json").read_text())
    assert on_disk["budgets"].keys() == out["budgets"].keys() == {"10", "100"}
    assert on_disk["T"] == 200 and on_disk["plain_ik_cost"] > 0
    for entry in on_disk["budgets"].values():
        for stats in entry.values():
            assert set(stats) >= {"median", "iqr", "per_seed_final", "wall_s"}
            assert stats["iqr"][0] <= stats["median"] <= stats["iqr"][1]
            assert len(stats["per_seed_final"]) == 2
    assert on_disk["budgets"]["100"]["pi2_best"]["median"] < on_disk["plain_ik_cost"]
    assert (tmp_path / "c_curves.png").exists()
    # Aggregating again without running reproduces the numbers; without --json and --out
    # it only prints them (nothing written where it runs, nor next to the runs).
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    written = sorted(tmp_path.rglob("*"))
    again = compare.main([*TOY_GRID, "--aggregate-only", "--runs-dir", str(tmp_path / "runs")])
    assert again["budgets"] == out["budgets"]
    assert sorted(tmp_path.rglob("*")) == written
    printed = capsys.readouterr().out
    assert f"plain IK: {out['plain_ik_cost']}" in printed and "    10 cma " in printed
    # The committed curves redraw the figure alone (no run, no JSON), one label a method.
    compare.main(
        [
            *["--env", "toy", "--runs-dir", str(tmp_path / "runs")],
            *["--plot-only", str(tmp_path / "c.json"), "--out", str(tmp_path / "figs")],
        ]
    )
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["c_curves.png"]
    assert sorted(tmp_path.rglob("*")) == sorted(
        [*written, tmp_path / "figs", *(tmp_path / "figs").iterdir()]
    )
    printed = capsys.readouterr().out.splitlines()
    assert [p.strip() for p in printed[1:]] == [
        f"{m} (2 seeds)" for m in ("pi2_thesis", "pi2_best", "cma")
    ]
    # On a "fresh clone": the archive, verified against the manifest, rebuilds the runs.
    (tmp_path / "clone").mkdir()
    (tmp_path / "clone" / "runs_manifest.json").write_text(json.dumps(manifest))
    cloned = compare.main(
        [
            *["--env", "toy", "--methods", "pi2_thesis,pi2_best,cma", "--budget-scale", "0.1"],
            *["--max-budget", "1000", "--seeds", "2", "--aggregate-only"],
            *["--json", str(tmp_path / "clone" / "e.json")],
            *["--runs-dir", str(tmp_path / "clone" / "runs")],
            *["--archive", str(tmp_path / "runs.tar.gz")],
        ]
    )
    assert cloned["budgets"] == out["budgets"]
    (tmp_path / "clone" / "runs_manifest.json").write_text(json.dumps({**manifest, "files": []}))
    with pytest.raises(SystemExit, match="differs from the expected"):
        compare.main(
            [
                *["--env", "toy", "--aggregate-only", "--runs-dir"],
                *[str(tmp_path / "clone" / "runs"), "--json", str(tmp_path / "clone" / "f.json")],
                *["--archive", str(tmp_path / "runs.tar.gz")],
            ]
        )


def test_mahalanobis_to_mixture_matches_a_loop():
    compare = _load("compare_policy_search")
    rng = np.random.default_rng(0)
    T, K, d = 6, 2, 3
    a = rng.standard_normal((T, K, d, d))
    covs = a @ np.swapaxes(a, -1, -2) + np.eye(d)
    means = rng.standard_normal((T, K, d))
    w = rng.dirichlet(np.ones(K), size=T)
    q = rng.standard_normal((T, d))
    got = compare.mahalanobis_to_mixture(q, w, means, covs)
    want = [
        sum(
            w[t, k]
            * np.sqrt((q[t] - means[t, k]) @ np.linalg.solve(covs[t, k], q[t] - means[t, k]))
            for k in range(K)
        )
        for t in range(T)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_help_runs_as_a_script():
    text = subprocess.run(
        [sys.executable, str(SCRIPTS / "train_sb3.py"), "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--episodes" in text and "pickle" in text


@pytest.mark.parametrize("name", ["train_pi2", "train_sb3", "compare_policy_search"])
def test_help_explains_every_flag(name):
    parser = _load(name).build_parser()
    for action in parser._actions:
        if action.option_strings and action.dest != "help":
            assert action.help, f"{action.option_strings} has no help"
    assert "--seed" in parser.format_help() or "--seeds" in parser.format_help()


def test_policy_class_floor_reaches_the_toy_optimum(tmp_path):
    """On the convex toy cost the L-BFGS-B reference must find the closed-form optimum."""
    from spil.policy_search.toy import ToySequencingCost

    floor = _load("policy_class_floor")
    out = floor.main(["--env", "toy", "--n-basis", "3,5", "--json", str(tmp_path / "f.json")])
    for n_basis in (3, 5):
        _, best = ToySequencingCost(n_basis=n_basis).optimum()
        got = out["n_basis"][str(n_basis)]
        assert got["best_cost"] == pytest.approx(best, rel=1e-4)
        assert got["best_cost"] < out["plain_ik_cost"]
    on_disk = json.loads((tmp_path / "f.json").read_text())
    assert [on_disk["n_basis"][k]["n_params"] for k in ("3", "5")] == [21, 35]
    assert "upper bound" in on_disk["description"] and "not a floor" in on_disk["description"]
    # The convex toy problem converges well within the iteration limit.
    assert [on_disk["n_basis"][k]["reached_iteration_limit"] for k in ("3", "5")] == [False] * 2


def test_policy_class_floor_writes_no_json_unless_asked(tmp_path, monkeypatch, capsys):
    floor = _load("policy_class_floor")
    committed = SCRIPTS.parent / "results" / "policy_class_floor.json"
    before = committed.stat().st_mtime_ns if committed.exists() else None
    monkeypatch.chdir(tmp_path)
    out = floor.main(["--env", "toy", "--n-basis", "2", "--max-iter", "3"])
    assert list(tmp_path.rglob("*")) == []
    assert (committed.stat().st_mtime_ns if committed.exists() else None) == before
    assert set(out["n_basis"]) == {"2"} and "O = 2: J_KL" in capsys.readouterr().out


@pytest.mark.parametrize("bad", [["--n-basis", "x"], ["--n-basis", "0"], ["--max-iter", "0"]])
def test_policy_class_floor_rejects_bad_flags(bad, tmp_path):
    floor = _load("policy_class_floor")
    with pytest.raises(SystemExit, match="must"):
        floor.main(["--env", "toy", "--json", str(tmp_path / "f.json"), *bad])


def test_docs_report_the_lbfgs_result_as_an_upper_bound(tmp_path):
    import build_docs_tables as tables

    (tmp_path / "policy_class_floor.json").write_text(
        json.dumps(
            {
                "max_iter": 100,
                "n_basis": {
                    "5": {"best_cost": 1712.4, "n_rollouts": 3600, "n_iterations": 100},
                    "10": {"best_cost": 1500.2, "n_rollouts": 900, "n_iterations": 31},
                },
                "ppo_10000_median": 1438.2,
            }
        )
    )
    text = tables.expand("{{ table:lbfgs }}", tables.Results(tmp_path))
    assert "within 100 iterations" in text and "an upper bound" in text and "not a floor" in text
    assert (
        "O = 5: 1712 (3600 rollouts, stopped at the iteration limit), O = 10: 1500 "
        "(900 rollouts); PPO at 10,000 rollouts: 1438." in text
    )


def _refuse_replace(monkeypatch):
    """Make every atomic write fail at its final rename (a crash just before it)."""
    import spil.io

    def refuse(src, dst):
        raise OSError("simulated crash before the rename")

    monkeypatch.setattr(spil.io.os, "replace", refuse)


def test_summary_is_written_atomically(tmp_path, monkeypatch):
    import build_docs_tables as tables

    (tmp_path / "summary.md").write_text("previous summary\n")
    _refuse_replace(monkeypatch)
    with pytest.raises(OSError, match="simulated crash"):
        tables.main(["--results", str(tmp_path), "--summary", str(tmp_path / "summary.md")])
    assert (tmp_path / "summary.md").read_text() == "previous summary\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.md"]  # no temp file left


def test_figures_are_written_atomically(tmp_path, monkeypatch):
    train_sb3 = _load("train_sb3")
    result = {"episodes": [0, 10], "cost": [3.0, 2.0], "algo": "ppo", "env_id": "x", "seed": 0}
    path = tmp_path / "curve.png"
    train_sb3.plot_curve(result, path)
    before = path.read_bytes()
    assert before.startswith(b"\x89PNG")
    _refuse_replace(monkeypatch)
    with pytest.raises(OSError, match="simulated crash"):
        train_sb3.plot_curve({**result, "cost": [5.0, 1.0]}, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curve.png"]


def test_train_pi2_runs_on_kuka_writing_with_the_generic_basis_policy(tmp_path):
    """A registered env without its own basis policy: two rollouts (one update of L = 2)."""
    train = _load("train_pi2")
    out = train.main(
        [
            "--env",
            "spil/KukaWriting-v0",
            "--budget",
            "2",
            "--samples",
            "2",
            "--exploration",
            "block",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert out["curve"]["rollouts"] == [0, 2]
    assert np.isfinite(out["plain_cost"]) and np.isfinite(out["final_cost"])
    # Residual Cartesian velocities barely move the cost: the thesis std 0.1 is kept.
    assert out["exploration"]["source"] == "calibrated" and out["exploration"]["std"] == 0.1
    assert out["optimizer"]["initial_covariance_trace"] == pytest.approx(0.01 * 15)
    from spil.io import load_npz

    assert load_npz(tmp_path / "theta.npz")["theta"].shape == (5, 3)
    assert (tmp_path / "learning_curve.png").stat().st_size > 0


@pytest.mark.parametrize(
    "path",
    [
        "results/train_pi2/toy_sequencing_pi2_seed0/result.json",
        "results/train_pi2/x/checkpoint/state_000001.npz",
        "results/train_sb3/spil_ICubSequencing-v0_ppo_seed0/model.zip",
    ],
)
def test_default_cli_outputs_are_ignored_by_git(path):
    root = SCRIPTS.parent
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    done = subprocess.run(["git", "check-ignore", "-q", path], cwd=root)
    assert done.returncode == 0, f"{path} is not ignored by .gitignore"


def test_train_sb3_report_states_what_was_saved():
    train = _load("train_sb3")
    text = train.report(
        {
            "algo": "sac",
            "env_id": "e",
            "final_cost": 91746.0,
            "final_cost_of": "model.zip",
            "trained_episodes": 3,
            "requested_episodes": 3,
            "gradient_updates": 0,
            "out_dir": "o",
            "notes": ["SAC did not train: ..."],
        }
    )
    assert "cost 91746 of model.zip after 3 training episodes" in text
    assert text.splitlines()[1] == "note: SAC did not train: ..."


_CACHE = {}


def _load_cached(name):
    if name not in _CACHE:
        _CACHE[name] = _load(name)
    return _CACHE[name]


_costs = st.floats(-1e12, 1e12, allow_nan=False).filter(lambda v: abs(v) > 1e-9)


@settings(max_examples=200, deadline=None)
@given(plain=_costs, final=st.floats(-1e12, 1e12, allow_nan=False))
def test_reduction_is_positive_exactly_when_the_cost_went_down(plain, final):
    red = _load_cached("train_pi2").reduction(plain, final)
    assert (red > 0) == (final < plain) and (red < 0) == (final > plain)
    assert red == pytest.approx((plain - final) / abs(plain))


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(1e-6, 1e6), sign=st.sampled_from([-1.0, 1.0]))
def test_calibrated_exploration_does_not_depend_on_the_cost_scale(scale, sign):
    """The tolerance is relative to |J(0)|: rescaling the cost changes nothing."""
    from spil.policy_search.problems import calibrate_exploration

    def cost(theta, seed):
        return scale * (sign * 100.0 + float(np.sum((theta / 0.004) ** 2)))

    got = calibrate_exploration(cost, (5, 7))
    # J(0) = +-100 scale; 0.01 adds ~ 219 scale (beyond 25 scale), 0.003 adds ~ 20 scale.
    assert got["std"] == 0.003
    assert got["plain_cost"] == scale * sign * 100.0


def test_policy_class_floor_from_the_posture_start(tmp_path):
    from spil.envs.icub.task import cached_task

    floor = _load("policy_class_floor")
    path = tmp_path / "f.json"
    out = floor.main(
        ["--start", "posture", "--n-basis", "5", "--max-iter", "1", "--json", str(path)]
    )
    task = cached_task(n_basis=5)
    run = out["n_basis"]["5"]
    assert out["start"] == "posture"
    warm = task.rollout_cost(task.posture_parameters(16.0, 3))
    assert run["start_cost"] == pytest.approx(warm, rel=1e-12)  # batched vs loop rollout
    assert run["curve"][0] == [0, run["start_cost"]]
    assert run["best_cost"] <= run["start_cost"] < out["plain_ik_cost"]
    plain = task.rollout_cost(np.zeros(task.n_parameters))
    assert out["plain_ik_cost"] == pytest.approx(plain, rel=1e-12)
    with pytest.raises(SystemExit, match="--start posture"):
        floor.main(["--env", "toy", "--start", "posture", "--json", str(path)])


def test_train_pi2_runs_a_configured_method(tmp_path, capsys):
    # --method takes optimiser, bases and start from spil.policy_search.configs: on the
    # iCub task pi2_best runs with 40 bases from the posture start, L = 10.
    from spil.policy_search.configs import METHOD_CONFIGS
    from spil.policy_search.problems import ICubTaskProblem, initial_parameters
    from spil.policy_search.sweep import method_problem

    train = _load("train_pi2")
    out = tmp_path / "run"
    res = train.main(["--method", "pi2_best", "--budget", "20", "--no-progress", "--out", str(out)])
    assert res["method"] == "pi2_best" and res["algo"] == "pi2"
    assert res["optimizer"]["n_samples"] == 10 and res["optimizer"]["theta0_shape"] == [40, 7]
    problem = method_problem("pi2_best", ICubTaskProblem())
    start = initial_parameters(problem, METHOD_CONFIGS["pi2_best"].start).ravel()
    assert res["curve"]["mean_cost"][0] == pytest.approx(problem.make_rollout()(start, 0))
    assert res["final_cost"] < res["curve"]["mean_cost"][0] < res["plain_cost"]
    with pytest.raises(SystemExit):
        train.main(["--method", "pi2_best", "--budget", "25", "--out", str(tmp_path / "b")])
    assert "--budget must be a positive multiple of --samples (10)" in capsys.readouterr().err


def test_fd_hessian_is_the_closed_form_on_the_quadratic_toy():
    from spil.policy_search.toy import ToySequencingCost

    floor = _load("policy_class_floor")
    toy = ToySequencingCost(n_basis=3)
    exact = toy._design.T @ toy._design / toy.pred_var  # J = |D theta - r|^2 / (2 s^2)
    x = np.random.default_rng(0).normal(size=toy.n_params)
    got = floor.fd_hessian(lambda thetas: np.array([toy(t) for t in thetas]), x, step=1e-2)
    np.testing.assert_allclose(got, exact, rtol=1e-5, atol=1e-6 * np.abs(exact).max())
    summary = floor.curvature(exact)
    w = np.linalg.eigvalsh(exact)
    assert summary["eig_max"] == pytest.approx(w[-1]) and summary["n_negative"] == 0
    rank = toy.n_basis * (toy.n_joints - 3)  # the design acts through a rank d - 3 projector
    assert np.sum(w > 1e-9 * w[-1]) == rank
    positive = np.sort(w)[-rank:]
    assert summary["eig_max_over_median_positive"] == pytest.approx(w[-1] / np.median(positive))


def _curve(end, step=10, complete=None):
    rollouts = list(range(0, end + 1, step))
    curve = {"rollouts": rollouts, "cost": [1000.0 / (1 + r) + 5 for r in rollouts]}
    return curve if complete is None else {**curve, "complete": complete}


def test_curve_labels_count_the_seeds_at_each_later_end():
    """PPO's 10 seeds reach 1,000 rollouts, 3 of them 10,000: the label says both (the
    figure's legend entries are these labels: test_compare_writes_the_documented_schema)."""
    compare = _load("compare_policy_search")
    ppo = {s: _curve(10_000 if s < 3 else 1000, step=100) for s in range(10)}
    assert compare.curve_label("ppo", ppo) == "ppo (10 seeds; 3 at 10,000)"
    three_ends = {0: _curve(730), **{s: _curve(10_000 if s < 4 else 1000) for s in range(1, 10)}}
    assert compare.curve_label("m", three_ends) == "m (10 seeds; 9 at 1,000; 3 at 10,000)"
    same = {s: _curve(1000, step=100) for s in range(10)}
    assert compare.curve_label("cma", same) == "cma (10 seeds)"
    # one seed alone past the others is not drawn there, so not counted there
    assert compare.curve_label("m", {0: _curve(100), 1: _curve(100), 2: _curve(1000)}) == (
        "m (3 seeds)"
    )
    assert compare.curve_label("m", {0: _curve(1000)}) == "m (1 seed)"
    late = {0: _curve(100, complete=False), 1: _curve(1000, complete=True)}
    assert compare.curve_label("m", late, min_seeds=1) == "m (2 seeds; 1 at 1,000, unfinished)"


def _plot_only_inputs(tmp_path, seeds=(0,), problem="toy_sequencing"):
    from spil.io import save_json
    from spil.policy_search.archive import CURVES_FORMAT

    summary = {
        "budgets": {"10": {"cma": {"seeds": list(seeds)}}},
        "plain_ik_cost": 500.0,
        "problem": problem,
    }
    save_json(tmp_path / "s.json", summary)
    runs = {"toy_sequencing_basis40/cma/seed_0": _curve(10, step=5)}
    save_json(tmp_path / "runs_curves.json", {"format": CURVES_FORMAT, "runs": runs})
    return ["--env", "toy", "--runs-dir", str(tmp_path / "runs")]


@pytest.mark.parametrize(
    "extra, message",
    [
        ([], "--plot-only draws into --out"),
        (["--out", "F", "--json", "x.json"], "drop --json"),
        (["--out", "F", "--tune", "--archive", "a.tar.gz"], "drop --tune, --archive"),
        (["--out", "F", "--env", "spil/ICubSequencing-v0"], "is of problem 'toy_sequencing'"),
    ],
)
def test_plot_only_refuses_what_it_cannot_do(tmp_path, capsys, extra, message):
    compare = _load("compare_policy_search")
    argv = [*_plot_only_inputs(tmp_path), "--plot-only", str(tmp_path / "s.json"), *extra]
    with pytest.raises(SystemExit):
        compare.main([a if a != "F" else str(tmp_path / "figs") for a in argv])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "figs").exists()


def test_plot_only_names_a_missing_curve_or_file(tmp_path, capsys):
    compare = _load("compare_policy_search")
    argv = [*_plot_only_inputs(tmp_path, seeds=(0, 1)), "--out", str(tmp_path / "figs")]
    with pytest.raises(SystemExit):
        compare.main([*argv, "--plot-only", str(tmp_path / "s.json")])
    assert "has no curve 'toy_sequencing_basis40/cma/seed_1'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        compare.main([*argv, "--plot-only", str(tmp_path / "missing.json")])
    assert "missing.json" in capsys.readouterr().err
    (tmp_path / "runs_curves.json").unlink()
    with pytest.raises(SystemExit):
        compare.main([*argv, "--plot-only", str(tmp_path / "s.json")])
    assert "runs_curves.json" in capsys.readouterr().err
    assert not (tmp_path / "figs").exists()


def test_tune_needs_json(capsys):
    compare = _load("compare_policy_search")
    with pytest.raises(SystemExit):
        compare.main(["--env", "toy", "--tune"])
    assert "--tune writes its study next to the summary" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("script", "argv", "flag"),
    [
        ("train_pi2", ["--env-kwargs", "max_null_speed=9"], "--env-kwargs"),
        ("train_pi2", ["--env", "spil/NoSuchEnv-v0"], "--env"),
        ("train_pi2", ["--samples", "0"], "--samples"),
        ("train_pi2", ["--budget", "-5"], "--budget"),
        ("train_pi2", ["--budget", "7"], "--budget"),
        ("train_pi2", ["--seed", "1.5"], "--seed"),
        ("train_pi2", ["--workers", "0"], "--workers"),
        ("train_pi2", ["--temperature", "nan"], "--temperature"),
        ("train_pi2", ["--decay", "2"], "--decay"),
        ("train_pi2", ["--algo", "cma", "--samples", "1"], "--samples"),
        ("train_pi2", ["--samples", "1000000000", "--budget", "1000000000"], "--samples"),
        ("train_pi2", ["--env", "toy", "--env-kwargs", "a=1"], "--env-kwargs"),
        ("train_pi2", ["--env-kwargs", "nonsense"], "--env-kwargs"),
        ("compare_policy_search", ["--env", "toy", "--seeds", "-1"], "--seeds"),
        ("compare_policy_search", ["--env", "toy", "--budget-scale", "nan"], "--budget-scale"),
        ("compare_policy_search", ["--env", "toy", "--methods", "foo"], "--methods"),
        ("compare_policy_search", ["--env", "spil/NoSuchEnv-v0"], "--env"),
        ("compare_policy_search", ["--env", "toy", "--env-kwargs", "x"], "--env-kwargs"),
        ("benchmark_checkpoint", ["--updates", "0"], "--updates"),
        ("benchmark_checkpoint", ["--methods", "ppo"], "--methods"),
    ],
)
def test_bad_values_are_argparse_errors_naming_the_flag(tmp_path, capsys, script, argv, flag):
    """Each refused before anything runs or is written; before, e.g. --samples 0 ended in a
    ZeroDivisionError and --env-kwargs max_null_speed=9 ran to the end."""
    with pytest.raises(SystemExit) as info:
        _load(script).main(
            [*argv, *(["--out", str(tmp_path / "o")] if script == "train_pi2" else [])]
        )
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert flag in err.splitlines()[-1] and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_train_pi2_refuses_a_planted_lock_without_touching_its_target(tmp_path):
    out = tmp_path / "D"
    out.mkdir()
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (out / ".lock").symlink_to("../victim")
    with pytest.raises(SystemExit, match="not a lock file"):
        _load("train_pi2").main(
            ["--env", "toy", "--budget", "5", "--no-progress", "--out", str(out)]
        )
    assert victim.read_text() == "precious\n"
