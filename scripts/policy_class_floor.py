"""Best open-loop cost found by gradient descent: an upper bound on the basis class's best.

PI^BB and CMA-ES search the open-loop basis policy ``a_t = Theta^T Phi(t)`` of (10.3)
with ``O`` bases per joint (``n_basis``, 5 by default), while PPO and SAC learn a
closed-loop policy that picks every step's null-space action. The two policy classes need
not have the same best cost. This script runs L-BFGS-B on the noise-free rollout cost from
``Theta = 0``, with finite-difference gradients (``n + 1`` rollouts each), for at most
``--max-iter`` iterations. The rollout of ``spil/ICubSequencing-v0`` is deterministic, so
the gradients are well defined except where an action touches its clip at +-1.

``best_cost`` is the lowest cost L-BFGS-B reached within the iteration limit, so it is an
*upper bound* on the best cost of the class, not a floor: a longer run, another start or
another method can go lower. In ``results/policy_class_floor.json`` every run stopped at its
limit of 100 iterations (``n_iterations == max_iter``; the ``message`` says so), and CMA-ES
at 10,000 rollouts (1596, ``results/compare_policy_search.json``) is below the O = 5 value
(1638). It is a white-box
reference, not a competitor in the comparison; the rollouts it spends are far above the
comparison budgets.

Usage::

    python scripts/policy_class_floor.py [--n-basis 5,10] [--max-iter 100] [--json PATH]
        [--start zeros|posture]

Each size's line is printed; the JSON is written only to ``--json PATH``.

``--start posture`` starts from the iCub prior's posture start instead of 0 (the start of
``pi2_best`` and ``cma``); each run then also records its ``start_cost``. ``--hessian``
adds the eigenvalues of the finite-difference Hessian at the start and at the best point
(``hessian_at_start``, ``hessian_at_best``: extremes, number of negative ones, quantiles
of the positive ones and max / median): how ill-conditioned the search is.

JSON: ``{"description", "plain_ik_cost", "T", "max_iter", "n_basis": {"<O>": {"n_params",
"best_cost", "n_rollouts", "n_iterations", "reached_iteration_limit", "message",
"theta_abs_max", "wall_s", "curve"}}, "ppo_10000_median"}`` (the last read from
``results/compare_policy_search.json`` when it exists). ``curve`` lists ``[rollouts, cost]``
after each iteration (rollouts counted as ``n + 1`` per batched value-and-gradient call; on
problems without a batched rollout, as scipy's function calls so far).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: E402, F401  (the scripts' bootstrap: BLAS threads, sys.path)
import numpy as np  # noqa: E402
from _runs import study_parser  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from spil.io import load_json, save_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

DESCRIPTION = (
    "best_cost: the lowest J_KL that finite-difference L-BFGS-B reached from Theta = 0 within "
    "max_iter iterations; an upper bound on the best cost of the open-loop basis policy "
    "class, not a floor (reached_iteration_limit: the run stopped at max_iter, not at "
    "convergence)"
)


def batched_value_and_gradient(batch, n: int, fd_step: float):
    """``theta -> (J(theta), forward-difference gradient)`` from one batched call of
    ``batch(thetas (n + 1, n)) -> costs`` per evaluation (``theta`` and its ``n`` steps)."""
    steps = fd_step * np.eye(n)

    def fun(theta):
        costs = np.asarray(batch(np.vstack([theta, theta + steps])), dtype=float)
        return costs[0], (costs[1:] - costs[0]) / fd_step

    return fun


def fd_hessian(batch, x: np.ndarray, step: float = 1e-3) -> np.ndarray:
    """Finite-difference Hessian ``(n, n)`` of ``batch(thetas) -> costs`` at ``x``.

    ``H_ij = (J(x + h e_i + h e_j) - J(x + h e_i) - J(x + h e_j) + J(x)) / h^2`` (exact for
    a quadratic up to rounding; O(h) otherwise), from ``n (n + 1) / 2 + n + 1`` rollouts in
    ``n + 1`` batched calls; symmetric by construction.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    n = x.size
    steps = step * np.eye(n)
    f0 = float(np.asarray(batch(x[None]))[0])
    fi = np.asarray(batch(x + steps), dtype=float)
    upper = np.zeros((n, n))
    for i in range(n):  # row i: the points x + h e_i + h e_j, j >= i, in one call
        fij = np.asarray(batch(x + steps[i] + steps[i:]), dtype=float)
        upper[i, i:] = (fij - fi[i] - fi[i:] + f0) / step**2
    return upper + np.triu(upper, 1).T


def curvature(hessian: np.ndarray) -> dict:
    """Eigenvalue summary of a Hessian: extremes, negatives, positive quantiles, spread.

    Eigenvalues within ``1e-9 max |eig|`` of 0 count as zero (rounding), neither negative
    nor positive.
    """
    w = np.linalg.eigvalsh(hessian)
    tol = 1e-9 * np.abs(w).max()
    pos = w[w > tol]
    q10, q50, q90 = np.percentile(pos, [10, 50, 90]) if pos.size else (np.nan,) * 3
    return {
        "eig_min": float(w[0]),
        "eig_max": float(w[-1]),
        "n_negative": int(np.sum(w < -tol)),
        "positive_eig_q10_q50_q90": [float(q10), float(q50), float(q90)],
        "eig_max_over_median_positive": float(w[-1] / q50) if pos.size else None,
    }


def lbfgs_best_cost(
    problem, max_iter: int, fd_step: float = 1e-5, theta0=None, hessian: bool = False
) -> dict:
    """L-BFGS-B from ``theta0`` (default ``Theta = 0``) on ``problem``'s rollout (seed 0);
    see the module notes.

    With a batched rollout (``rollout.batch``, the iCub task) the ``n + 1`` rollouts of a
    finite-difference gradient run in one call; otherwise scipy differentiates the scalar
    rollout itself (same step, same forward differences).
    """
    rollout = problem.make_rollout()
    n = int(np.prod(problem.theta_shape))
    start = time.perf_counter()
    x0 = np.zeros(n) if theta0 is None else np.asarray(theta0, dtype=np.float64).ravel()
    start_cost = float(rollout(x0, 0))
    if hasattr(rollout, "batch"):
        fun, jac = batched_value_and_gradient(rollout.batch, n, fd_step), True
    else:
        fun, jac = (lambda theta: rollout(theta, 0)), None
    evaluations = {"n": 0}

    def counted(theta):
        evaluations["n"] += 1
        return fun(theta)

    curve = [[0, start_cost]]

    def record(intermediate_result):
        per_eval = n + 1 if jac else 1
        used = evaluations["n"] * per_eval
        curve.append([used, float(intermediate_result.fun)])

    res = minimize(
        counted,
        x0,
        jac=jac,
        method="L-BFGS-B",
        options={"maxiter": int(max_iter), "eps": fd_step},
        callback=record,
    )
    if not np.isfinite(res.fun):
        raise RuntimeError(f"L-BFGS-B ended at a non-finite cost ({res.fun})")
    extra = {}
    if hessian:
        batch = getattr(rollout, "batch", None) or (
            lambda thetas: np.array([rollout(t, 0) for t in thetas])
        )
        extra = {
            "hessian_at_start": curvature(fd_hessian(batch, x0)),
            "hessian_at_best": curvature(fd_hessian(batch, res.x)),
        }
    return {
        "n_params": n,
        "best_cost": float(res.fun),
        "n_rollouts": int(res.nfev) * (n + 1 if jac else 1),
        "n_iterations": int(res.nit),
        "reached_iteration_limit": bool(res.nit >= int(max_iter)),
        "message": str(res.message),
        "theta_abs_max": float(np.max(np.abs(res.x))),
        "wall_s": time.perf_counter() - start,
        "start_cost": start_cost,
        "curve": curve,
        **extra,
    }


def build_parser() -> argparse.ArgumentParser:
    p = study_parser(__doc__, "problem: a registered spil/ env id, or 'toy'")
    p.add_argument("--n-basis", default="5,10", help="comma-separated bases per joint O")
    p.add_argument("--max-iter", type=int, default=100, help="L-BFGS-B iterations per O")
    p.add_argument(
        "--hessian",
        action="store_true",
        help="also the finite-difference Hessian's eigenvalues at the start and at the best "
        "point (n (n + 1) / 2 + n + 1 rollouts each; fd_hessian)",
    )
    p.add_argument(
        "--start",
        choices=("zeros", "posture"),
        default="zeros",
        help="Theta_0: 0 (plain IK) or the iCub prior's posture start "
        "(spil.policy_search.sweep.POSTURE_START)",
    )
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        help="write the JSON here (none if omitted; the committed run: "
        "results/policy_class_floor.json)",
    )
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    from spil.policy_search.problems import ToyProblem, make_problem

    try:
        sizes = [int(s) for s in args.n_basis.split(",") if s.strip()]
    except ValueError:
        msg = f"--n-basis must be comma-separated integers, got {args.n_basis!r}"
        raise SystemExit(msg) from None
    if not sizes or min(sizes) < 1:
        raise SystemExit(f"--n-basis must list positive integers, got {args.n_basis!r}")
    if args.max_iter < 1:
        raise SystemExit(f"--max-iter must be >= 1, got {args.max_iter}")
    out: dict = {
        "env": args.env,
        "description": DESCRIPTION,
        "max_iter": args.max_iter,
        "start": args.start,
        "n_basis": {},
    }
    for n_basis in sizes:
        if args.env in ("toy", "toy_sequencing"):
            problem = ToyProblem(n_basis=n_basis)
        elif args.env in ("icub", "spil/ICubSequencing-v0"):
            problem = make_problem(args.env, {"n_basis": n_basis})
        else:  # envs without their own basis policy: the generic one with O bases
            problem = make_problem(args.env, n_basis=n_basis)
        theta0 = None
        if args.start == "posture":
            from spil.policy_search.configs import POSTURE_START
            from spil.policy_search.problems import initial_parameters

            try:
                theta0 = initial_parameters(problem, POSTURE_START)
            except ValueError as exc:
                raise SystemExit(f"--start posture: {exc}") from None
        r = out["n_basis"][str(n_basis)] = lbfgs_best_cost(
            problem, args.max_iter, theta0=theta0, hessian=args.hessian
        )
        # Theta = 0 gives zero actions whatever O is: one plain-IK cost for all sizes.
        out["T"] = int(problem.T)
        if theta0 is None:
            out["plain_ik_cost"] = r.pop("start_cost")
        else:
            zeros = np.zeros(int(np.prod(problem.theta_shape)))
            out["plain_ik_cost"] = float(problem.make_rollout()(zeros, 0))
        limit = ", iteration limit reached" if r["reached_iteration_limit"] else ""
        print(
            f"O = {n_basis}: J_KL {r['best_cost']:.1f} after {r['n_rollouts']} rollouts "
            f"({r['n_iterations']} iterations{limit}, {r['wall_s']:.0f} s)",
            flush=True,
        )
    compare = ROOT / "results" / "compare_policy_search.json"
    if compare.exists():
        ppo = load_json(compare).get("budgets", {}).get("10000", {}).get("ppo")
        out["ppo_10000_median"] = None if not ppo else ppo.get("median")
    if args.json is not None:
        save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
