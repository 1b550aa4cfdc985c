"""
The moments of a region in a translated and scaled frame: ``(x - g) / s``.

``nb_shift_moments`` sums the exact binomial expansion of every moment (the tables
``SHIFT_DST`` ...); its two common term counts go to the unrolled kernels of
``shift_unrolled`` (written by ``shift_source`` from these tables), any other to the table
loop ``nb_shift_table``. The clustering's merges and the fits' local frames use it.
"""

from math import comb

import numba
import numpy as np
from quadgrasp_core.decomposition.moments import MONOMIAL_INDEX, MONOMIALS
from quadgrasp_core.decomposition.shift_unrolled import nb_shift_all, nb_shift_low


def _shift_tables():
    """Return the terms of the binomial expansion of x'^a = ((x - g) / s)^a over moments."""
    dst, src, coef, gexp = [], [], [], []
    for k, (a, b, c) in enumerate(MONOMIALS):
        for i in range(a + 1):
            for j in range(b + 1):
                for m in range(c + 1):
                    dst.append(k)
                    src.append(MONOMIAL_INDEX[i, j, m])
                    sign = (-1) ** ((a - i) + (b - j) + (c - m))
                    coef.append(sign * comb(a, i) * comb(b, j) * comb(c, m))
                    gexp.append((a - i, b - j, c - m))
    degree = MONOMIALS.sum(axis=1)
    return (np.array(dst, dtype=np.int64), np.array(src, dtype=np.int64),
            np.array(coef, dtype=np.float64), np.array(gexp, dtype=np.int64),
            degree.astype(np.int64))


# Terms of the moment translation: out[DST] += COEF * g^GEXP * mom[SRC], then out[k] is
# divided by s^(DEGREE[k] + 2) (the area element scales by s^2).
SHIFT_DST, SHIFT_SRC, SHIFT_COEF, SHIFT_GEXP, MOMENT_DEGREE = _shift_tables()
# All the terms, and the first ones, which give the 10 moments of degree <= 2 (a plane fit's).
SHIFT_TERMS = int(len(SHIFT_DST))
SHIFT_TERMS_LOW = int(np.searchsorted(SHIFT_DST, np.count_nonzero(MOMENT_DEGREE <= 2)))


@numba.njit(cache=True, nogil=True)
def nb_shift_moments(mom, g, s, out, n_terms=SHIFT_TERMS):
    """
    Write the moments of a region in the frame (x - g) / s (exact binomial translation).

    Only the first ``n_terms`` translation terms are summed (they run by destination moment,
    the moments by degree): ``SHIFT_TERMS`` gives all 35, ``SHIFT_TERMS_LOW`` the 10 of degree
    <= 2 (the rest of ``out`` is then left as it was). These two go to the unrolled kernels of
    ``shift_unrolled`` (the same sums, 6-10 times faster), any other count to the table loop.
    """
    if n_terms == SHIFT_TERMS:
        nb_shift_all(mom, g, s, out)
        return
    if n_terms == SHIFT_TERMS_LOW:
        nb_shift_low(mom, g, s, out)
        return
    nb_shift_table(mom, g, s, out, n_terms)


@numba.njit(cache=True, nogil=True)
def nb_shift_table(mom, g, s, out, n_terms):
    """Write the moments of the frame (x - g) / s from the first ``n_terms`` table terms."""
    gp = np.empty((3, 5))
    for d in range(3):
        gp[d, 0] = 1.0
        for k in range(1, 5):
            gp[d, k] = gp[d, k - 1] * g[d]
    n_out = SHIFT_DST[n_terms - 1] + 1
    for k in range(n_out):
        out[k] = 0.0
    for t in range(n_terms):
        out[SHIFT_DST[t]] += (SHIFT_COEF[t] * gp[0, SHIFT_GEXP[t, 0]] * gp[1, SHIFT_GEXP[t, 1]]
                              * gp[2, SHIFT_GEXP[t, 2]] * mom[SHIFT_SRC[t]])
    inv = 1.0 / s
    pw = np.empty(7)
    pw[0] = 1.0
    for k in range(1, 7):
        pw[k] = pw[k - 1] * inv
    for k in range(n_out):
        out[k] *= pw[MOMENT_DEGREE[k] + 2]
