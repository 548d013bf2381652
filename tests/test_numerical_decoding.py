"""The numerical decoding module: its separable damped-Newton minimiser. Budget: < 1 s."""

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from spil.imitation.numerical_decoding import minimize_separable


def test_minimize_separable_solves_each_row_independently_of_the_batch():
    rng = np.random.default_rng(3)
    q, k = 40, 3
    c = rng.normal(scale=10.0, size=(q, k))
    b = rng.normal(size=(q, k, k))
    a = b @ np.swapaxes(b, 1, 2) + 0.1 * np.eye(k)  # SPD, condition numbers up to ~1e3

    def fun(x, idx):
        d = x - c[idx]
        ad = np.einsum("qij,qj->qi", a[idx], d)
        # a quartic term keeps it non-quadratic: Newton needs several damped steps
        loss = np.einsum("qi,qi->q", d, ad) + 0.25 * np.sum(d**4, axis=1)
        return loss, 2.0 * ad + d**3

    x = minimize_separable(fun, np.zeros((q, k)), max_iter=200)
    assert_allclose(x, c, atol=1e-8 * np.abs(c).max())
    # a row's result does not depend on the other rows it is solved with
    alone = minimize_separable(lambda x, idx: fun(x, idx + 7), np.zeros((1, k)), max_iter=200)
    assert_array_equal(alone[0], x[7])
