"""Optimise the open-loop basis policy of a spil env with PI^BB (Eq. 10.16) or CMA-ES.

Any registered ``spil/`` id works: the iCub env brings its own basis policy (Eq. 10.3);
an env without one (``spil/KukaWriting-v0``, ``spil/KukaPolishing-v0``) is driven by the
generic ``spil.policy_search.problems.GaussianBasisPolicy`` (5 normalised Gaussian bases in time
per action dimension, squashed into the action box; ``Theta = 0`` is the zero action).

Examples::

    # The thesis setting on the iCub sequencing task (20 updates of 5 rollouts):
    python scripts/train_pi2.py --env spil/ICubSequencing-v0 --budget 100 --seed 0
    # The writing task, residual actions from 5 bases per Cartesian axis:
    python scripts/train_pi2.py --env spil/KukaWriting-v0 --budget 50
    # Range-normalised weights and per-joint covariance adaptation, 1,000 rollouts:
    python scripts/train_pi2.py --weighting range --exploration block --budget 1000
    # pycma's CMA-ES through the same rollout function:
    python scripts/train_pi2.py --algo cma --budget 1000

A run checkpoints into ``--out`` as it goes; the same command with ``--resume`` continues
it bit-identically (a larger ``--budget`` extends it), ``--fresh`` deletes it and starts
over, and without either flag an ``--out`` that holds a run is refused. The output
directory receives ``result.json`` (``final_cost`` is the cost of the saved ``theta.npz``;
``reduction`` the share of ``|J(0)|`` removed, negative if the cost rose), ``theta.npz``
(final parameters), ``learning_curve.png`` and ``checkpoint/``. The default
``results/train_pi2/`` is ignored by git.

PI^BB's default exploration (``--covariance auto``) is the thesis's ``1e-2`` on the iCub
task and is calibrated to the env's action elsewhere: on the KUKA ``joint_tanh`` envs the
thesis value makes every sample cost 10-30 times ``|J(0)|``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _bench  # noqa: E402, F401  (the scripts' bootstrap: BLAS threads, sys.path)
import numpy as np  # noqa: E402
from _runs import add_existing_flags, existing_mode, refusal  # noqa: E402

from spil.io import load_npz, save_figure, save_json, save_npz  # noqa: E402
from spil.policy_search._files import (  # noqa: E402
    CorruptStateError,
    DirectoryLock,
    RunDirectoryBusy,
    remove_orphans,
)

ROOT = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--env",
        default="spil/ICubSequencing-v0",
        help="any registered spil/ env id (spil.envs.ENV_IDS), or 'toy' "
        "(synthetic linear-Gaussian cost) (default: %(default)s)",
    )
    p.add_argument(
        "--env-kwargs", default="", help="env options as key=value,key=value (default: none)"
    )
    p.add_argument(
        "--algo",
        choices=("pi2", "cma"),
        default="pi2",
        help="PI^BB or pycma's CMA-ES (default: %(default)s)",
    )
    p.add_argument(
        "--method",
        choices=_BLACK_BOX_METHODS,
        default=None,
        help="run a configuration of spil.policy_search.configs instead (its optimiser, "
        "bases per joint and start Theta_0, e.g. pi2_best: the tuned PI^BB from the iCub "
        "prior's posture start); the optimiser flags are then ignored (default: none)",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=100,
        help="rollouts (episodes), a multiple of --samples (default: %(default)s, "
        "the thesis's 20 updates x 5)",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=5,
        help="rollouts per update, L (PI^BB) or popsize (CMA-ES) (default: %(default)s)",
    )
    p.add_argument(
        "--covariance",
        type=_covariance,
        default="auto",
        help="PI^BB initial exploration variance, Sigma_eps = c I, or 'auto': the thesis's "
        "1e-2 on the iCub task and the toy cost, calibrated to the env's action otherwise "
        "(spil.policy_search.problems.calibrate_exploration; its probe rollouts are reported "
        "in result.json, not counted in --budget) (default: %(default)s)",
    )
    p.add_argument(
        "--weighting",
        choices=("exponential", "range"),
        default="exponential",
        help="PI^BB cost-to-weight map: exp(-J/lambda) (thesis) or the "
        "range-normalised exp(-h (J-Jmin)/(Jmax-Jmin)) (default: %(default)s)",
    )
    p.add_argument(
        "--temperature",
        type=float,
        default=0.3,
        help="lambda of the exponential weighting (default: %(default)s)",
    )
    p.add_argument(
        "--eliteness",
        type=float,
        default=10.0,
        help="h of the range-normalised weighting (default: %(default)s)",
    )
    p.add_argument(
        "--exploration",
        choices=("fixed", "decay", "diagonal", "block", "full"),
        default="fixed",
        help="how Sigma_eps evolves: fixed (thesis), decay, diagonal or per-joint "
        "block covariance adaptation, or full adaptation (collapses for L << n; "
        "not recommended) (default: %(default)s)",
    )
    p.add_argument(
        "--decay",
        type=float,
        default=0.95,
        help="factor per update for --exploration decay (default: %(default)s)",
    )
    p.add_argument(
        "--learning-rate",
        type=float,
        default=0.5,
        help="blend of the new covariance estimate for the adaptive explorations "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--floor",
        type=float,
        default=1e-4,
        help="smallest exploration variance allowed (default: %(default)s)",
    )
    p.add_argument(
        "--sigma0", type=float, default=0.1, help="CMA-ES initial step size (default: %(default)s)"
    )
    p.add_argument(
        "--cma-diagonal", action="store_true", help="separable CMA-ES (learn variances only)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser and the rollouts")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes evaluating the rollouts of an update in parallel (default: %(default)s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: results/train_pi2/<env>_<algo>_seed<seed>)",
    )
    add_existing_flags(p)
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def _covariance(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number or 'auto', got {text!r}")
    return value


_parse_kwargs = _bench.parse_kwargs


_BLACK_BOX_METHODS = ("pi2_thesis", "pi2_best", "cma", "pi2_zero", "cma_zero", "cma_diag")


def make_optimizer(args, problem, covariance: float = 1e-2):
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2

    theta0 = np.zeros(problem.theta_shape)
    if args.algo == "cma":
        return CMAES(
            theta0, args.sigma0, popsize=args.samples, diagonal=args.cma_diagonal, seed=args.seed
        )
    weighting = (
        {"kind": "exponential", "temperature": args.temperature}
        if args.weighting == "exponential"
        else {"kind": "range", "eliteness": args.eliteness}
    )
    exploration = {
        "fixed": {"kind": "fixed"},
        "decay": {"kind": "decay", "decay": args.decay, "floor": args.floor},
        "diagonal": {"kind": "diagonal", "learning_rate": args.learning_rate, "floor": args.floor},
        "block": {
            "kind": "block",
            "labels": problem.block_labels(),
            "learning_rate": args.learning_rate,
            "floor": args.floor,
        },
        "full": {"kind": "full", "learning_rate": args.learning_rate, "floor": args.floor},
    }[args.exploration]
    return PI2(
        theta0,
        covariance,
        n_samples=args.samples,
        weighting=weighting,
        exploration=exploration,
        seed=args.seed,
    )


def plot_curve(result, plain_cost, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(result.rollouts, result.mean_cost, "-o", ms=2, label="noise-free mean")
    upd = result.rollouts[1:]
    ax.plot(upd, result.sample_mean_cost, ".", ms=3, alpha=0.6, label="mean of the L rollouts")
    ax.axhline(plain_cost, color="k", ls="--", lw=1, label="Theta = 0")
    if np.nanmin(result.mean_cost) > 0 and plain_cost > 0:  # e.g. KUKA costs are negative
        ax.set_yscale("log")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("cost")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


#: The files of a run in --out; ``--fresh`` deletes these (and ``checkpoint/``) only.
RUN_FILES = ("result.json", "theta.npz", "learning_curve.png")


def reduction(plain_cost: float, final_cost: float) -> float | None:
    """``(J_plain - J_final) / |J_plain|``: the share of ``|J_plain|`` removed.

    Positive when the cost went down, negative when it went up, whatever the sign of the
    costs (the KUKA envs' costs are negative); ``None`` for ``J_plain = 0``.
    """
    if plain_cost == 0 or not np.isfinite(plain_cost):
        return None
    return (plain_cost - final_cost) / abs(plain_cost)


def _delete_run(out: Path) -> None:
    import shutil

    for name in RUN_FILES:
        if (out / name).is_file():
            (out / name).unlink()
    if (out / "checkpoint").is_dir():
        shutil.rmtree(out / "checkpoint")


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    from spil.policy_search.problems import make_problem

    problem = make_problem(args.env, _parse_kwargs(args.env_kwargs))
    if args.method is not None:
        from spil.policy_search.sweep import make_optimizer as method_optimizer
        from spil.policy_search.sweep import method_problem

        problem = method_problem(args.method, problem)
        try:
            args.samples = method_optimizer(args.method, problem, args.seed).n_samples
        except ValueError as exc:
            raise SystemExit(f"--method {args.method}: {exc}") from None
        args.algo = "cma" if args.method.startswith("cma") else "pi2"
    if args.budget < 1 or args.budget % args.samples:
        raise SystemExit(f"--budget must be a positive multiple of --samples ({args.samples})")
    out = Path(
        args.out
        or ROOT
        / "results"
        / "train_pi2"
        / f"{problem.name}_{args.method or args.algo}_seed{args.seed}"
    )
    try:
        with DirectoryLock(out):
            return _main_locked(args, problem, out)
    except (RunDirectoryBusy, CorruptStateError) as exc:
        raise SystemExit(str(exc)) from None


def _main_locked(args, problem, out: Path) -> dict:
    from spil.policy_search.problems import default_exploration
    from spil.policy_search.runner import run_policy_search

    ckpt = out / "checkpoint"
    remove_orphans(out)  # temporary files of a killed run's atomic writes (we hold the lock)
    mode = existing_mode(args)
    holds_run = (ckpt / "checkpoint.json").exists() or (out / "result.json").exists()
    if holds_run and mode == "error":
        raise SystemExit(refusal(out))
    if mode == "restart":
        _delete_run(out)
    rollout = problem.make_rollout()
    if args.method is not None:
        from spil.policy_search.sweep import make_optimizer as method_optimizer
        from spil.policy_search.sweep import method_options

        optimizer = method_optimizer(args.method, problem, args.seed)
        exploration = {"method": args.method, "options": repr(method_options(args.method))}
    elif args.algo == "pi2" and args.covariance == "auto":
        exploration = default_exploration(problem, rollout)
    elif args.algo == "pi2":
        exploration = {"covariance": args.covariance, "source": "--covariance"}
    else:
        exploration = None
    if args.method is None:
        optimizer = make_optimizer(
            args, problem, exploration["covariance"] if exploration else args.sigma0
        )
    pool = None
    map_fn = None
    if args.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"))
        map_fn = pool.map
    try:
        result = run_policy_search(
            optimizer,
            rollout,
            args.budget // args.samples,
            seed=args.seed,
            checkpoint_dir=ckpt,
            map_fn=map_fn,
            progress=not args.no_progress,
            desc=f"{args.algo} {problem.name}",
        )
    except ValueError as exc:
        if "different run" in str(exc) or "rollout cost changed" in str(exc):
            raise SystemExit(f"{exc}\n(--fresh deletes the run in {out} and starts over)") from None
        raise
    finally:
        if pool is not None:
            pool.shutdown()
    save_npz(out / "theta.npz", theta=result.mean.reshape(problem.theta_shape))
    # The reported cost is that of the saved parameters, read back from theta.npz.
    saved = load_npz(out / "theta.npz")["theta"]
    plain_cost = float(rollout(np.zeros(saved.size), 0))
    final_cost = float(rollout(saved.ravel(), 0))
    plot_curve(
        result,
        plain_cost,
        out / "learning_curve.png",
        f"{args.algo} on {problem.name}, seed {args.seed}",
    )
    summary = {
        "env": args.env,
        "algo": args.algo,
        "method": args.method,
        "seed": args.seed,
        "budget": args.budget,
        "optimizer": optimizer.config(),
        "exploration": exploration,
        "plain_cost": plain_cost,
        "final_cost": final_cost,
        "final_cost_of": "theta.npz",
        "reduction": reduction(plain_cost, final_cost),
        "curve": result.as_dict(),
        "out_dir": str(out),
    }
    save_json(out / "result.json", summary)
    if args.json is not None:
        save_json(args.json, summary)
    if hasattr(rollout, "close"):
        rollout.close()
    return summary


def report(res: dict) -> str:
    """What the run saved, in words."""
    red = res["reduction"]
    change = "" if red is None else f" ({'-' if red >= 0 else '+'}{abs(red):.1%} of |J(0)|)"
    text = (
        f"{res['algo']} on {res['env']}: cost {res['plain_cost']:.6g} (Theta = 0) -> "
        f"{res['final_cost']:.6g}{change} for theta.npz after {res['budget']} rollouts; "
        f"output in {res['out_dir']}"
    )
    exploration = res.get("exploration") or {}
    if exploration.get("source") == "calibrated":
        text += (
            f"\nnote: exploration std {exploration['std']:g} calibrated to the env's action "
            f"with {exploration['rollouts']} probe rollouts (not counted in the budget)"
        )
    return text


if __name__ == "__main__":
    print(report(main()))
