"""KL-mode via-point outputs on fixed cases, for the bit-identity test of
``test_via_point_reach.py`` (``python tests/_kl_via_cases.py PATH`` writes them)."""

import sys

import numpy as np

from spil.imitation import fit_reference, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint

VIA_VARIANCES = (1e-16, 1e-10, 1e-5, 1e-2, 1.0, 1e2, 1e4)


def _synthetic(n=200):
    t = np.linspace(0.0, 1.0, n)
    mu = np.stack([50 * np.sin(4 * t), 30 * np.cos(3 * t)], axis=1)
    cov = (1.0 + t)[:, None, None] * np.array([[1.0, 0.3], [0.3, 0.5]])
    return ReferenceTrajectory(t, mu, cov)


def kl_via_outputs() -> dict[str, np.ndarray]:
    """Means and covariances of adapted KL estimators, keyed by case name."""
    out = {}
    ref = fit_reference(load_lasa("NShape", n_points=100), n_components=10, n_points=1000)
    ref = ref.in_seconds()
    t = np.linspace(0.0, ref.duration, 157)
    for covariance in ("full", "approx"):
        est = SP(mode="kl", covariance=covariance).fit(ref)
        for s in VIA_VARIANCES:
            for weight in (np.inf, 10.0):
                vp = ViaPoint(2.5, position=[-30.0, 20.0], covariance=s * np.eye(2), weight=weight)
                m, c = est.with_via_points(vp).predict(t)
                key = f"lasa_{covariance}_{s:g}_{weight:g}"
                out[key + "_mean"], out[key + "_cov"] = m, c
    syn = _synthetic()
    q = np.linspace(-0.2, 1.2, 111)
    for solver in ("exact", "nystrom"):
        est = SP(kappa=100.0, reg=1e-4, mode="kl", solver=solver).fit(syn)
        vias = [
            ViaPoint(0.2, position=[10.0, -5.0], covariance=1e-8 * np.eye(2)),
            ViaPoint(0.55, position=[-20.0, 0.0], covariance=np.diag([1e3, 2.0]), weight=1e3),
        ]
        chained = est.with_via_points(vias[0]).with_via_points(vias[1])
        for name, model in (("once", est.with_via_points(vias)), ("chained", chained)):
            m, c = model.predict(q)
            out[f"syn_{solver}_{name}_mean"], out[f"syn_{solver}_{name}_cov"] = m, c
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **kl_via_outputs())
