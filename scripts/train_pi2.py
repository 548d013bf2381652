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

import _bench  # (the scripts' bootstrap: BLAS threads, sys.path)
import numpy as np
from _runs import (
    add_counts,
    existing_mode,
    int_at_least,
    positive_float,
    problem_from_flags,
    refusal,
    run_in,
    run_parser,
)

from spil.io import load_npz, save_json, save_npz
from spil.policy_search._files import remove_orphans

ROOT = Path(__file__).resolve().parents[1]
_BLACK_BOX_METHODS = ("pi2_thesis", "pi2_best", "cma", "pi2_zero", "cma_zero", "cma_diag")


def _unit_interval(text: str) -> float:
    """An argparse type: a number in (0, 1]."""
    value = positive_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text!r}")
    return value


def _covariance(text: str) -> float | str:
    return text if text == "auto" else positive_float(text)


def build_parser() -> argparse.ArgumentParser:
    p = run_parser(
        __doc__,
        "spil/ICubSequencing-v0",
        "any registered spil/ env id (spil.envs.ENV_IDS), or 'toy' (synthetic "
        "linear-Gaussian cost)",
    )
    p.add_argument("--algo", choices=("pi2", "cma"), default="pi2", help="PI^BB or pycma's CMA-ES")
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
        type=int_at_least(1),
        default=100,
        help="rollouts (episodes), a multiple of --samples (default: %(default)s, "
        "the thesis's 20 updates x 5)",
    )
    counts = (
        ("--samples", 5, "rollouts per update, L (PI^BB) or popsize (CMA-ES, >= 2)"),
        ("--workers", 1, "processes evaluating the rollouts of an update in parallel"),
    )
    add_counts(p, counts, show_default=True)
    _optimizer_flags(p)
    return p


def _optimizer_flags(p: argparse.ArgumentParser) -> None:
    """The settings of the two optimisers (ignored with --method)."""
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
    floats = (
        ("--temperature", positive_float, 0.3, "lambda of the exponential weighting"),
        ("--eliteness", positive_float, 10.0, "h of the range-normalised weighting"),
        ("--decay", _unit_interval, 0.95, "factor per update for --exploration decay, (0, 1]"),
        (
            "--learning-rate",
            _unit_interval,
            0.5,
            "blend of the new covariance estimate for the adaptive explorations, (0, 1]",
        ),
        ("--floor", positive_float, 1e-4, "smallest exploration variance allowed"),
        ("--sigma0", positive_float, 0.1, "CMA-ES initial step size"),
    )
    p.add_argument(
        "--exploration",
        choices=("fixed", "decay", "diagonal", "block", "full"),
        default="fixed",
        help="how Sigma_eps evolves: fixed (thesis), decay, diagonal or per-joint "
        "block covariance adaptation, or full adaptation (collapses for L << n; "
        "not recommended) (default: %(default)s)",
    )
    for flag, kind, default, text in floats:
        p.add_argument(flag, type=kind, default=default, help=f"{text} (default: %(default)s)")
    p.add_argument(
        "--cma-diagonal", action="store_true", help="separable CMA-ES (learn variances only)"
    )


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
    adapt = {"learning_rate": args.learning_rate, "floor": args.floor}
    exploration = {
        "fixed": {"kind": "fixed"},
        "decay": {"kind": "decay", "decay": args.decay, "floor": args.floor},
        "diagonal": {"kind": "diagonal", **adapt},
        "block": {"kind": "block", "labels": problem.block_labels(), **adapt},
        "full": {"kind": "full", **adapt},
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
    plt = _bench.pyplot()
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
    _bench.save_plot(fig, path, dpi=120)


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


def validated_problem(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """The problem of ``--env`` / ``--env-kwargs`` / ``--method``, checked by the env itself,
    with ``--samples`` and ``--budget`` checked against the optimiser; argparse errors."""
    problem = problem_from_flags(parser, args.env, args.env_kwargs)
    if args.method is not None:
        from spil.policy_search.sweep import make_optimizer as method_optimizer
        from spil.policy_search.sweep import method_problem

        try:
            problem = method_problem(args.method, problem)
            args.samples = method_optimizer(args.method, problem, args.seed).n_samples
        except (TypeError, ValueError) as exc:
            parser.error(f"--method {args.method}: {exc}")
        args.algo = "cma" if args.method.startswith("cma") else "pi2"
    if args.algo == "cma" and args.samples < 2:
        parser.error(f"--samples: CMA-ES needs a population of at least 2, got {args.samples}")
    if args.budget % args.samples:
        parser.error(f"--budget must be a positive multiple of --samples ({args.samples})")
    if args.method is None:
        try:  # the optimiser's own checks (e.g. the memory an update of --samples needs)
            make_optimizer(args, problem, 1e-2 if args.algo == "pi2" else args.sigma0)
        except ImportError as exc:
            parser.error(f"--algo {args.algo}: {exc}")
        except (TypeError, ValueError) as exc:
            parser.error(f"--samples {args.samples}: {exc}")
    return problem


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    problem = validated_problem(parser, args)
    out = Path(
        args.out
        or ROOT
        / "results"
        / "train_pi2"
        / f"{problem.name}_{args.method or args.algo}_seed{args.seed}"
    )
    return run_in(out, lambda: _main_locked(args, problem, out))


def _optimizer(args, problem, rollout):
    """``(optimizer, exploration record)`` of the flags (or of ``--method``)."""
    from spil.policy_search.problems import default_exploration

    if args.method is not None:
        from spil.policy_search.sweep import make_optimizer as method_optimizer
        from spil.policy_search.sweep import method_options

        optimizer = method_optimizer(args.method, problem, args.seed)
        return optimizer, {"method": args.method, "options": repr(method_options(args.method))}
    if args.algo == "pi2" and args.covariance == "auto":
        exploration = default_exploration(problem, rollout)
    elif args.algo == "pi2":
        exploration = {"covariance": args.covariance, "source": "--covariance"}
    else:
        exploration = None
    covariance = exploration["covariance"] if exploration else args.sigma0
    return make_optimizer(args, problem, covariance), exploration


def _search(args, problem, optimizer, rollout, ckpt: Path, out: Path):
    """:func:`run_policy_search` into ``ckpt``, on ``--workers`` processes."""
    from spil.policy_search.runner import run_policy_search

    pool = map_fn = None
    if args.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"))
        map_fn = pool.map
    try:
        return run_policy_search(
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
        if "beyond the requested" in str(exc):
            raise SystemExit(f"--budget: {exc} (give a larger --budget)") from None
        raise
    finally:
        if pool is not None:
            pool.shutdown()


def _main_locked(args, problem, out: Path) -> dict:
    ckpt = out / "checkpoint"
    remove_orphans(out)  # temporary files of a killed run's atomic writes (we hold the lock)
    mode = existing_mode(args)
    holds_run = (ckpt / "checkpoint.json").exists() or (out / "result.json").exists()
    if holds_run and mode == "error":
        raise SystemExit(refusal(out))
    if mode == "restart":
        _delete_run(out)
    rollout = problem.make_rollout()
    optimizer, exploration = _optimizer(args, problem, rollout)
    result = _search(args, problem, optimizer, rollout, ckpt, out)
    save_npz(out / "theta.npz", theta=result.mean.reshape(problem.theta_shape))
    # The reported cost is that of the saved parameters, read back from theta.npz.
    saved = load_npz(out / "theta.npz")["theta"]
    plain_cost = float(rollout(np.zeros(saved.size), 0))
    final_cost = float(rollout(saved.ravel(), 0))
    title = f"{args.algo} on {problem.name}, seed {args.seed}"
    plot_curve(result, plain_cost, out / "learning_curve.png", title)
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
