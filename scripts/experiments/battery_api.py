"""More slots of the bad-input battery (:mod:`experiments.battery`): the hyperparameters,
counts, choices and arrays of the rest of the public API -- the DMP, manifold, sequencing,
phase, transfer and kernel helpers of :mod:`spil.imitation` and the optimisers, weightings
and exploration updates of :mod:`spil.policy_search`.

Each slot is a function of one value and the set of value labels it may legitimately take
(those are checked, every other label must be refused).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from experiments.battery import (
    BAD_COUNTS,
    NON_FINITE,
    NON_POSITIVE,
    NOT_NUMBERS,
    Case,
    World,
    _finite,
    _finite_spd,
    _sp,
    bad_arrays,
)

# a slot takes any value on purpose (bad inputs are the point): its argument is Any
Slots = dict[str, tuple[Callable[[Any], object], set[str]]]

ZERO = {"zero"}
NONE = {"none"}
ANY_SIGN = {"zero", "negative", "tiny_negative"}
SCALAR_VALUES = {**NOT_NUMBERS, **NON_FINITE, **NON_POSITIVE}
COUNT_VALUES = BAD_COUNTS
CHOICE_VALUES = {
    "empty": "",
    "upper": "KL",
    "padded": " kl",
    "unknown": "nope",
    "none": None,
    "int": 1,
    "bytes": b"kl",
    "list": ["kl"],
}


def _cases(group: str, slots: Slots, values: dict[str, object], check=_finite) -> list[Case]:
    out = []
    for slot, (fn, ok) in slots.items():
        for label, value in values.items():
            out.append(
                Case(group, f"{slot}={label}", lambda fn=fn, v=value: fn(v), label not in ok, check)
            )
    return out


def _t(n=30):
    return np.linspace(0.0, 1.0, n)


# ------------------------------------------------------------------------- scalars
def model_scalar_slots(w: World) -> Slots:
    """The estimators' and solvers' real hyperparameters (checked at ``fit``)."""
    from spil.imitation.adaptation import KinematicEstimator
    from spil.imitation.baselines.kmp import KMP
    from spil.imitation.baselines.promp import ProMP
    from spil.imitation.solvers import NystromKernelWeights

    t = _t()
    small = w.small
    return {
        "Kinematic.acceleration_weight": (
            lambda v: (
                KinematicEstimator(minimize_jerk=True, acceleration_weight=v)
                .fit(small)
                .predict([0.5])
            ),
            ZERO,
        ),
        "Kinematic.delta": (
            lambda v: (
                KinematicEstimator(derivatives="finite_difference", delta=v)
                .fit(small)
                .predict([0.5])
            ),
            set(),
        ),
        "KMP.time_scale": (lambda v: KMP(time_scale=v).fit(small).predict([0.5]), set()),
        "KMP.duration": (lambda v: KMP(duration=v).fit(small).predict([0.5]), NONE),
        "KMP.replace_tol": (lambda v: KMP(replace_tol=v).fit(small).predict([0.5]), NONE | ZERO),
        "Nystrom.memory_budget": (
            lambda v: NystromKernelWeights(memory_budget=v).fit(t),
            set(),
        ),
        "Nystrom.reg": (lambda v: NystromKernelWeights(reg=v).fit(t), set()),
        "Nystrom.kernel": (lambda v: NystromKernelWeights(v).fit(t), set()),
        "ProMP.with_via_points.position_covariances": (
            lambda v: (
                ProMP(n_basis=10)
                .fit(w.demos)
                .with_via_points([0.5], positions=[[0.0, 0.0]], position_covariances=v)
                .predict([0.5])
            ),
            NONE,
        ),
        "KMP.with_via_points.position_covariances": (
            lambda v: (
                KMP()
                .fit(small)
                .with_via_points([0.5], positions=[[0.0, 0.0]], position_covariances=v)
                .predict([0.5])
            ),
            NONE,
        ),
        "SP.with_via_points.weight": (
            lambda v: (
                _sp(mode="rkl")
                .fit(small)
                .with_via_points(_via(0.5, [0.0, 0.0], weight=v))
                .predict([0.5])
            ),
            {"inf"},
        ),
    }


def helper_scalar_slots(w: World) -> Slots:
    """The real parameters of the kernels, DMP parts, sequencing and references."""
    from spil.imitation import GaussianKernel
    from spil.imitation.adaptation.phase import RatePhase
    from spil.imitation.derivative_kernels import finite_difference_kernel
    from spil.imitation.divergences import kl_rkl_combination
    from spil.imitation.dmp import (
        DMP,
        CanonicalSystem,
        NormalizedGaussianBasis,
        SpringDamperSystem,
        TanhJointMap,
        ridge_weights,
    )
    from spil.imitation.gmr import fit_gmr
    from spil.imitation.kernels import rbf_kernel
    from spil.imitation.manifolds import Sphere
    from spil.imitation.reference import ReferenceTrajectory
    from spil.imitation.sequencing import ActivationSchedule, normalized_gaussian_basis

    t = _t()
    y = np.c_[np.sin(3 * t), t]
    feats = np.c_[np.ones(30), t]
    eye = np.tile(0.01 * np.eye(2), (40, 1, 1))
    return {
        "GaussianKernel.kappa": (lambda v: GaussianKernel(v).matrix(t[:3], t[:3]), set()),
        "rbf_kernel.kappa": (lambda v: rbf_kernel(t, t, kappa=v), set()),
        "CanonicalSystem.alpha_s": (lambda v: CanonicalSystem(v).phase(t), set()),
        "SpringDamperSystem.alpha": (lambda v: SpringDamperSystem(alpha=v), set()),
        "SpringDamperSystem.beta": (lambda v: SpringDamperSystem(beta=v), set()),
        "NormalizedGaussianBasis.alpha_s": (lambda v: NormalizedGaussianBasis(5, v), set()),
        "NormalizedGaussianBasis.overlap": (
            lambda v: NormalizedGaussianBasis(5, overlap=v),
            set(),
        ),
        "ridge_weights.reg": (lambda v: ridge_weights(feats, y, reg=v), ZERO),
        "TanhJointMap.margin": (lambda v: TanhJointMap([-1.0, -1.0], [1.0, 1.0], margin=v), set()),
        "DMP.alpha_s": (lambda v: DMP(n_basis=10, alpha_s=v).fit(t, y).rollout(20), NONE),
        "DMP.alpha_g": (lambda v: DMP(n_basis=10, alpha_g=v).fit(t, y).rollout(20), NONE),
        "DMP.beta": (lambda v: DMP(n_basis=10, beta=v).fit(t, y).rollout(20), NONE),
        "DMP.amplitude_tol": (lambda v: DMP(n_basis=10, amplitude_tol=v).fit(t, y), ZERO),
        "Sphere.radius": (lambda v: Sphere(2, radius=v), set()),
        "kl_rkl_combination.kl_weight": (lambda v: kl_rkl_combination(v, 1.0), ZERO),
        "kl_rkl_combination.rkl_weight": (lambda v: kl_rkl_combination(1.0, v), ZERO),
        "ActivationSchedule.duration": (lambda v: ActivationSchedule(duration=v), set()),
        "ActivationSchedule.transition": (lambda v: ActivationSchedule(transition=v), set()),
        "normalized_gaussian_basis.duration": (
            lambda v: normalized_gaussian_basis(t, 4, v),
            set(),
        ),
        "normalized_gaussian_basis.h": (lambda v: normalized_gaussian_basis(t, 4, 1.0, v), NONE),
        "fit_gmr.reg_covar": (lambda v: fit_gmr(w.demos, 2, reg_covar=v), ZERO),
        "fit_gmr.tol": (lambda v: fit_gmr(w.demos, 2, tol=v), ZERO),
        "finite_difference_kernel.delta": (
            lambda v: finite_difference_kernel(t, t, 6.0, 1, 0, delta=v),
            set(),
        ),
        "ReferenceTrajectory.duration": (
            lambda v: ReferenceTrajectory(np.linspace(0, 1, 40), np.ones((40, 2)), eye, v),
            NONE,
        ),
        "RatePhase.start": (lambda v: RatePhase(t, np.ones(30), v)(np.array([0.5])), ANY_SIGN),
    }


def _via(t, pos, **kw):
    from spil.imitation import ViaPoint

    return ViaPoint(t, position=pos, **kw)


def manifold_scalar_slots(w: World) -> Slots:
    from spil.imitation.manifolds import Sphere, learn_manifold_prior
    from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
    from spil.imitation.manifolds.frechet import frechet_mean_fixed_step, weighted_frechet_mean
    from spil.imitation.manifolds.gmm import RiemannianGaussianMixture

    ph = np.linspace(0, 1, 30)
    pts = np.c_[np.cos(ph), np.sin(ph), 0 * ph]
    sphere = Sphere(2)
    wts = np.full(30, 1 / 30)
    prior = learn_manifold_prior(sphere, ph, pts, n_components=2, n_reference=20)
    ref = prior.reference_

    def fit_sp(name):  # the slot of one ManifoldSP hyperparameter: fit with it set to v
        return lambda v: ManifoldStructuredPredictionEstimator(sphere, **{name: v}).fit(ref)

    return {
        "learn_manifold_prior.kappa": (
            lambda v: learn_manifold_prior(sphere, ph, pts, 2, 20, kappa=v),
            set(),
        ),
        "learn_manifold_prior.reg": (
            lambda v: learn_manifold_prior(sphere, ph, pts, 2, 20, reg=v),
            set(),
        ),
        "learn_manifold_prior.duration": (
            lambda v: learn_manifold_prior(sphere, ph, pts, 2, 20, duration=v),
            NONE,
        ),
        **{f"ManifoldSP.{name}": (fit_sp(name), set()) for name in ("reg", "kappa")},
        "ManifoldSP.tol": (lambda v: fit_sp("tol")(v).predict([0.5]), ZERO),
        **{
            f"ManifoldSP.{name}": (fit_sp(name), set())
            for name in ("max_cancellation", "eig_margin")
        },
        "RiemannianGMM.tol": (
            lambda v: RiemannianGaussianMixture(sphere, 2, tol=v).fit(pts),
            ZERO,
        ),
        "RiemannianGMM.reg_covar": (
            lambda v: RiemannianGaussianMixture(sphere, 2, reg_covar=v).fit(pts),
            set(),
        ),
        "weighted_frechet_mean.tol": (
            lambda v: weighted_frechet_mean(sphere, pts, wts, tol=v).means,
            ZERO,
        ),
        "weighted_frechet_mean.armijo": (
            lambda v: weighted_frechet_mean(sphere, pts, wts, armijo=v).means,
            set(),
        ),
        "frechet_mean_fixed_step.eta": (
            lambda v: frechet_mean_fixed_step(sphere, pts, wts, eta=v)[0],
            set(),
        ),
    }


def policy_search_scalar_slots(w: World) -> Slots:
    from spil.policy_search.basis import BasisPolicy
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2
    from spil.policy_search.toy import Quadratic
    from spil.policy_search.updates import (
        DecayingExploration,
        DiagonalAdaptation,
        FullAdaptation,
    )
    from spil.policy_search.weighting import (
        ExponentialWeighting,
        RankWeighting,
        TargetESSWeighting,
    )

    costs = np.array([3.0, 1.0, 2.0, 5.0])
    return {
        "PI2.covariance": (lambda v: PI2(np.zeros(3), v).ask(), set()),
        "CMAES.sigma0": (lambda v: CMAES(np.zeros(3), v).ask(), set()),
        "ExponentialWeighting.temperature": (lambda v: ExponentialWeighting(v)(costs), set()),
        "TargetESSWeighting.target": (lambda v: TargetESSWeighting(v)(costs), set()),
        "TargetESSWeighting.max_eliteness": (
            lambda v: TargetESSWeighting(max_eliteness=v)(costs),
            set(),
        ),
        "RankWeighting.fraction": (lambda v: RankWeighting(v)(costs), set()),
        "DecayingExploration.decay": (lambda v: DecayingExploration(decay=v), set()),
        "DecayingExploration.floor": (lambda v: DecayingExploration(floor=v), ZERO),
        "DiagonalAdaptation.learning_rate": (lambda v: DiagonalAdaptation(learning_rate=v), set()),
        "DiagonalAdaptation.floor": (lambda v: DiagonalAdaptation(floor=v), ZERO),
        "FullAdaptation.learning_rate": (lambda v: FullAdaptation(learning_rate=v), set()),
        "FullAdaptation.floor": (lambda v: FullAdaptation(floor=v), ZERO),
        "BasisPolicy.duration": (lambda v: BasisPolicy(4, 2, duration=v), set()),
        "Quadratic.noise_std": (lambda v: Quadratic(np.zeros(2), noise_std=v), ZERO),
    }


def scalar_cases(w: World) -> list[Case]:
    slots = {**model_scalar_slots(w), **helper_scalar_slots(w), **manifold_scalar_slots(w)}
    return _cases("scalar2", slots, SCALAR_VALUES, _finite_spd) + _cases(
        "policy_search", policy_search_scalar_slots(w), SCALAR_VALUES
    )


# -------------------------------------------------------------------------- counts
def count_slots(w: World) -> Slots:
    from spil.imitation import load_lasa
    from spil.imitation.derivative_kernels import hermite_derivatives
    from spil.imitation.dmp import DMP, NormalizedGaussianBasis
    from spil.imitation.gmr import fit_gmr
    from spil.imitation.manifolds import Sphere
    from spil.imitation.manifolds.demos import cylinder_demos, orientation_demos, sphere_u_demos
    from spil.imitation.manifolds.gmm import RiemannianGaussianMixture
    from spil.imitation.manifolds.gmr import joint_manifold
    from spil.imitation.sequencing import ActivationSchedule, normalized_gaussian_basis
    from spil.imitation.solvers import NystromKernelWeights

    t = _t()
    ph = np.linspace(0, 1, 30)
    pts = np.c_[np.cos(ph), np.sin(ph), 0 * ph]
    dmp = DMP(n_basis=10).fit(t, np.c_[t, t])
    return {
        "Nystrom.n_inducing.fit": (
            lambda v: NystromKernelWeights(n_inducing=v).fit(t),
            {"none_"},
        ),
        "Nystrom.block_size.fit": (lambda v: NystromKernelWeights(block_size=v).fit(t), set()),
        "Nystrom.random_state": (lambda v: NystromKernelWeights(random_state=v).fit(t), ZERO),
        "SP.random_state": (lambda v: _sp(random_state=v).fit(w.small), ZERO),
        "NormalizedGaussianBasis.n_basis": (lambda v: NormalizedGaussianBasis(v), set()),
        "normalized_gaussian_basis.n_basis": (
            lambda v: normalized_gaussian_basis(t, v, 1.0),
            set(),
        ),
        "RiemannianGMM.n_components": (
            lambda v: RiemannianGaussianMixture(Sphere(2), v).fit(pts),
            set(),
        ),
        "RiemannianGMM.max_iter": (
            lambda v: RiemannianGaussianMixture(Sphere(2), 2, max_iter=v).fit(pts),
            set(),
        ),
        "ActivationSchedule.n_tasks": (lambda v: ActivationSchedule(n_tasks=v), set()),
        "ActivationSchedule.base_task": (lambda v: ActivationSchedule(base_task=v), ZERO),
        "sphere_u_demos.n_points": (lambda v: sphere_u_demos(n_points=v), set()),
        "sphere_u_demos.n_demos": (lambda v: sphere_u_demos(n_demos=v), set()),
        "cylinder_demos.n_points": (lambda v: cylinder_demos(n_points=v), set()),
        "orientation_demos.n_demos": (lambda v: orientation_demos(n_demos=v), set()),
        "fit_gmr.n_components": (lambda v: fit_gmr(w.demos, v), set()),
        "fit_gmr.max_iter": (lambda v: fit_gmr(w.demos, 2, max_iter=v), set()),
        "hermite_derivatives.max_order": (
            lambda v: hermite_derivatives(np.ones(3), 6.0, v),
            ZERO,
        ),
        "load_lasa.n_points": (lambda v: load_lasa("NShape", n_points=v), {"none_"}),
        "DMP.rollout.n_steps": (lambda v: dmp.rollout(v), {"none_"}),
        "joint_manifold.n_inputs": (lambda v: joint_manifold(Sphere(2), v), set()),
        "KMP.max_system_size": (lambda v: _kmp(max_system_size=v).fit(w.small), set()),
    }


def _kmp(**kw):
    from spil.imitation.baselines.kmp import KMP

    return KMP(**kw)


def policy_search_count_slots(w: World) -> Slots:
    from spil.policy_search.basis import BasisPolicy
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2

    return {
        "PI2.n_samples": (lambda v: PI2(np.zeros(3), n_samples=v).ask(), set()),
        "PI2.reuse": (lambda v: PI2(np.zeros(3), reuse=v).ask(), ZERO),
        "CMAES.popsize": (lambda v: CMAES(np.zeros(3), popsize=v).ask(), set()),
        "BasisPolicy.n_basis": (lambda v: BasisPolicy(v, 2), set()),
        "BasisPolicy.action_dim": (lambda v: BasisPolicy(4, v), set()),
    }


def count_cases(w: World) -> list[Case]:
    return _cases("count2", count_slots(w), COUNT_VALUES, _finite_spd) + _cases(
        "policy_search", policy_search_count_slots(w), COUNT_VALUES
    )


# ------------------------------------------------------------------------- choices
def choice_slots(w: World) -> Slots:
    from spil.imitation import GaussianMixture, load_lasa
    from spil.imitation.adaptation import KinematicEstimator, transfer_reference
    from spil.imitation.adaptation.superposition import blend_references
    from spil.imitation.dmp import DMP
    from spil.imitation.manifolds import Sphere, learn_manifold_prior
    from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
    from spil.imitation.manifolds.gmm import RiemannianGaussianMixture
    from spil.imitation.solvers import make_kernel_weights
    from spil.policy_search.updates import make_exploration
    from spil.policy_search.weighting import make_weighting

    t = _t()
    ph = np.linspace(0, 1, 30)
    pts = np.c_[np.cos(ph), np.sin(ph), 0 * ph]
    refs = [w.small, w.small]
    kernel = _sp().fit(w.small).kernel_
    mref = learn_manifold_prior(Sphere(2), ph, pts, n_components=2, n_reference=20).reference_
    return {
        "SP.mode": (lambda v: _sp(mode=v).fit(w.small), set()),
        "SP.covariance": (lambda v: _sp(covariance=v).fit(w.small), set()),
        "SP.solver": (lambda v: _sp(solver=v).fit(w.small), set()),
        "GMM.init_params": (lambda v: GaussianMixture(2, init_params=v).fit(w.x), set()),
        "load_lasa.name": (lambda v: load_lasa(v), set()),
        "load_lasa.kind": (lambda v: load_lasa("NShape", kind=v), set()),
        "Kinematic.derivatives": (lambda v: KinematicEstimator(derivatives=v).fit(w.small), set()),
        "transfer_reference.kernel": (
            lambda v: transfer_reference(w.ref, [0, 40, 79], w.ref.means[[0, 40, 79]], kernel=v),
            set(),
        ),
        "blend_references.mode": (lambda v: blend_references(refs, [0.5, 0.5], mode=v), set()),
        "blend_references.covariance": (
            lambda v: blend_references(refs, [0.5, 0.5], covariance=v),
            set(),
        ),
        "DMP.method": (lambda v: DMP(n_basis=10, method=v).fit(t, np.c_[t, t]), set()),
        "ManifoldSP.covariance": (
            lambda v: ManifoldStructuredPredictionEstimator(Sphere(2), covariance=v).fit(mref),
            set(),
        ),
        "ManifoldSP.solver": (
            lambda v: ManifoldStructuredPredictionEstimator(Sphere(2), solver=v).fit(mref),
            set(),
        ),
        "RiemannianGMM.init": (
            lambda v: RiemannianGaussianMixture(Sphere(2), 2, init=v).fit(pts),
            set(),
        ),
        "make_kernel_weights.solver": (lambda v: make_kernel_weights(v, 10, kernel, 1e-6), set()),
        "make_weighting": (lambda v: make_weighting(v), set()),
        "make_exploration": (lambda v: make_exploration(v), set()),
    }


def choice_cases(w: World) -> list[Case]:
    return _cases("choice", choice_slots(w), CHOICE_VALUES)


# -------------------------------------------------------------------------- arrays
ArraySlots = dict[str, tuple[tuple[int, ...], Callable[[Any], object], set[str]]]
BIG = {"huge_1e200", "huge_1e300"}


def model_array_slots(w: World) -> ArraySlots:
    """Array arguments of the mixtures, via-points and adapted models."""
    from spil.imitation import GaussianMixture, ViaPoint
    from spil.imitation.adaptation import KinematicEstimator
    from spil.imitation.baselines.kmp import KMP
    from spil.imitation.baselines.promp import ProMP

    kin = KinematicEstimator().fit(w.small)
    promp = ProMP(n_basis=10).fit(w.demos)
    kmp = KMP().fit(w.small)
    big = BIG
    return {
        "GMM.score_samples": ((5, 2), lambda a: w.gmm.score_samples(a), {"empty"}),
        "GMM.predict_proba": ((5, 2), lambda a: w.gmm.predict_proba(a), {"empty"}),
        "GMM.fit.sample_weight": (
            (80,),
            lambda a: GaussianMixture(2).fit(w.x, sample_weight=a),
            {"none", *big},
        ),
        "ViaPoint.velocity": ((2,), lambda a: ViaPoint(0.5, velocity=a), set()),
        "Kinematic.with_via_points.velocity": (
            (2,),
            lambda a: kin.with_via_points(ViaPoint(0.5, velocity=a)).predict([0.5]),
            set(),
        ),
        "ProMP.with_via_points.positions": (
            (1, 2),
            lambda a: promp.with_via_points([0.5], positions=a).predict([0.5]),
            set(),
        ),
        "KMP.with_via_points.positions": (
            (1, 2),
            lambda a: kmp.with_via_points([0.5], positions=a).predict([0.5]),
            set(),
        ),
        "SP.with_via_points.position": (
            (2,),
            lambda a: _sp(mode="rkl").fit(w.small).with_via_points(_via(0.5, a)).predict([0.5]),
            set(),
        ),
    }


def helper_array_slots(w: World) -> ArraySlots:
    """Array arguments of the Gaussian, KL, metric, kernel, phase and DMP helpers."""
    from spil.imitation import metrics
    from spil.imitation.adaptation.phase import RatePhase
    from spil.imitation.dmp import GaussianObstacleCoupling, TanhJointMap, ridge_weights
    from spil.imitation.gaussian import log_gaussian
    from spil.imitation.gmm_kl import gaussian_kl, kl_gmm_gaussian
    from spil.imitation.kernels import rbf_kernel
    from spil.imitation.manifolds import Sphere
    from spil.imitation.sequencing import blend_gaussians

    eye2 = np.eye(2)
    t = _t()
    big = BIG
    return {
        "log_gaussian.x": ((5, 2), lambda a: log_gaussian(a, np.zeros(2), eye2), {"empty"}),
        "log_gaussian.covariance": (
            (2, 2),
            lambda a: log_gaussian(np.zeros((3, 2)), np.zeros(2), a),
            set(big),
        ),
        "gaussian_kl.cov_p": (
            (2, 2),
            lambda a: gaussian_kl(np.zeros(2), a, np.zeros(2), eye2),
            set(big),
        ),
        "kl_gmm_gaussian.weights": (
            (3,),
            lambda a: kl_gmm_gaussian(
                a, np.zeros((3, 2)), np.tile(eye2, (3, 1, 1)), np.zeros(2), eye2
            ),
            set(),
        ),
        "mahalanobis_to_mixture.q": (
            (4, 2),
            lambda a: metrics.mahalanobis_to_mixture(a, [1.0], np.zeros((1, 2)), eye2[None]),
            set(big),
        ),
        "spd_distances.a": (
            (3, 2, 2),
            lambda a: metrics.spd_distances(a, np.tile(eye2, (3, 1, 1))),
            set(),
        ),
        "blend_gaussians.weights": (
            (4, 2),
            lambda a: blend_gaussians(a, np.zeros((2, 4, 2)), np.tile(eye2, (2, 4, 1, 1))),
            set(),
        ),
        "rbf_kernel.a": ((5,), lambda a: rbf_kernel(a, t), {"empty"}),
        "RatePhase.rates": ((30,), lambda a: RatePhase(t, a), set(big)),
        "RatePhase.times": ((30,), lambda a: RatePhase(a, np.ones(30)), set()),
        "GaussianObstacleCoupling.center": (
            (2,),
            lambda a: GaussianObstacleCoupling(a, 1.0, 0.1),
            set(),
        ),
        "TanhJointMap.q_min": ((2,), lambda a: TanhJointMap(a, [2.0, 2.0]), set()),
        "Sphere.center": ((3,), lambda a: Sphere(2, center=a), {"none"}),
        "ridge_weights.features": (
            (30, 2),
            lambda a: ridge_weights(a, np.ones((30, 2))),
            {"wrong_width"},
        ),
    }


def array_cases(w: World) -> list[Case]:
    cases = []
    for slot, (shape, fn, ok) in {**model_array_slots(w), **helper_array_slots(w)}.items():
        for label, arr in bad_arrays(shape).items():
            cases.append(
                Case(
                    "array2",
                    f"{slot}={label}",
                    lambda fn=fn, a=arr: fn(a),
                    label not in ok,
                    _finite_spd,
                )
            )
    return cases


def all_cases(w: World) -> list[Case]:
    return scalar_cases(w) + count_cases(w) + choice_cases(w) + array_cases(w)
