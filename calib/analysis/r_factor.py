"""The R factor of a tall matrix, by blocks of rows (a tall-skinny QR).

The analysis needs of a tall Jacobian only what its R factor keeps: column norms, singular values, least-squares
fits between columns, a projection of some columns out of the others (the trailing block of ``R``). One Householder
QR of all the rows (``numpy.linalg.qr``) walks the whole matrix once per block of columns, and its work arrays are
as large as the matrix: on a Jacobian of about a thousand rows that is memory traffic, not arithmetic. Here the rows
are cut into blocks that stay in cache, each block is reduced to its own R factor, and the stacked factors are
reduced again (Demmel, Grigori, Hoemmen and Langou, "Communication-optimal parallel and sequential QR and LU
factorizations", SIAM J. Sci. Comput. 34, 2012). Each step is a Householder QR, so the result is as backward stable
as one QR of the whole; it equals that QR's R up to the signs of its rows and rounding.
"""

from __future__ import annotations

import numpy as np

BLOCK_ENTRIES = 32768
"""Entries of one block of rows (256 KiB of float64: a block and its work stay in a core's cache)."""


def r_factor(A: np.ndarray, order: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """The upper-triangular ``R`` (min(m, n), n) with ``RᵀR = BᵀB`` to rounding, ``B = (A · diag(scale))[:, order]``.

    Args:
        A: (m, n) any matrix; tall ones (m well above n) are reduced by blocks of rows.
        order: (n,) the columns' order in ``B`` (default ``A``'s own).
        scale: (n,) a factor per column of ``A`` (default none). Each block of rows is scaled and reordered on its
            own, so that ``B`` is never built.

    Returns:
        (min(m, n), n) upper triangular (upper trapezoidal when m < n).
    """
    m, n = A.shape
    rows = max(2 * n, BLOCK_ENTRIES // max(n, 1))
    cols = slice(None) if order is None else order
    factor = None if scale is None else np.asarray(scale, dtype=float)[cols]
    blocks = (A[i: i + rows, cols] if factor is None else A[i: i + rows, cols] * factor for i in range(0, m, rows))
    if m <= rows:
        return np.linalg.qr(next(blocks), mode="r")
    return r_factor(np.vstack([np.linalg.qr(block, mode="r") for block in blocks]))
