"""The R factor by blocks of rows is one QR's R factor, up to the signs of its rows."""

import numpy as np
import pytest

from calib.analysis.r_factor import BLOCK_ENTRIES, r_factor


@pytest.mark.parametrize("m, n", [(968, 96), (963, 75), (3000, 7), (50, 40), (30, 40), (2 * BLOCK_ENTRIES // 20 + 3, 20)])
def test_equals_one_qr_up_to_row_signs(m, n):
    rng = np.random.default_rng(m * n)
    A = rng.standard_normal((m, n)) * np.logspace(-3, 3, n)  # columns of very different sizes
    order = rng.permutation(n)
    scale = rng.uniform(0.1, 10.0, n)
    B = (A * scale)[:, order]
    R = r_factor(A, order, scale)
    reference = np.linalg.qr(B, mode="r")
    assert R.shape == reference.shape
    assert np.array_equal(R, np.triu(R))
    signs = np.sign(np.diag(R)) * np.sign(np.diag(reference))
    np.testing.assert_allclose(signs[:, None] * R, reference, rtol=0, atol=1e-12 * np.abs(reference).max())


def test_rank_deficient_columns_keep_their_null_space():
    """Exact dependencies stay exact: the singular values past the rank are rounding, as one QR's."""
    rng = np.random.default_rng(7)
    base = rng.standard_normal((1200, 30))
    A = np.hstack([base, base[:, :10] @ rng.standard_normal((10, 12))])  # 12 dependent columns: rank 30 of 42
    s = np.linalg.svd(r_factor(A), compute_uv=False)
    s_ref = np.linalg.svd(A, compute_uv=False)
    np.testing.assert_allclose(s[:30], s_ref[:30], rtol=1e-12)
    assert s[30] < 1e-13 * s[0] and s_ref[30] < 1e-13 * s_ref[0]
