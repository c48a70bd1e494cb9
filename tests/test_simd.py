"""The vector adds of the force loop (granmech.engine.simd): the same bits as scalar adds.

Every expected value is numpy's elementwise add or subtract of the same
operands, compared bit for bit (signed zeros, subnormals, infinities and
NaN payloads included).
"""

import re

import numba
import numpy as np
import pytest

from granmech.engine import forces
from granmech.engine.simd import add4, add_sub4, copy4, sub4


def _operands(rows, seed):
    rng = np.random.default_rng(seed)
    special = np.array([0.0, -0.0, 5e-324, -5e-324, np.inf, -np.inf, 1e308, -1e308, 1.0, -1.0])
    dst = rng.choice(np.concatenate([special, rng.normal(size=40)]), size=(rows, 8))
    src = rng.choice(np.concatenate([special, rng.normal(size=40) * 1e-3]), size=4 * rows)
    return dst, src


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


@numba.njit
def _apply(dst, src, i, j, k, o, which):
    if which == 0:
        add4(dst, i, k, src, o)
    elif which == 1:
        sub4(dst, i, k, src, o)
    else:
        add_sub4(dst, i, j, k, src, o)


@pytest.mark.parametrize("which", [0, 1, 2])
def test_vector_adds_equal_scalar_adds(which):
    dst, src = _operands(6, which)
    for i, j, k, o in ((0, 5, 0, 0), (3, 1, 4, 8), (5, 0, 2, 20), (2, 3, 1, 3)):
        want = dst.copy()
        s = src[o:o + 4]
        if which == 0:
            want[i, k:k + 4] = want[i, k:k + 4] + s
        elif which == 1:
            want[i, k:k + 4] = want[i, k:k + 4] - s
        else:
            want[i, k:k + 4] = want[i, k:k + 4] + s
            want[j, k:k + 4] = want[j, k:k + 4] - s
        _apply(dst, src, np.uint64(i), np.uint64(j), k, np.uint64(o), which)
        assert np.array_equal(_bits(dst), _bits(want))


def test_copy4_copies_four_values_of_a_row():
    rows, src = _operands(3, 7)

    @numba.njit
    def run(dst, o, r, i, k):
        copy4(dst, o, r, i, k)

    dst = np.full(12, 7.0)
    run(dst, 5, rows, 2, 3)
    want = np.full(12, 7.0)
    want[5:9] = rows[2, 3:7]
    assert np.array_equal(_bits(dst), _bits(want))


def test_refuses_arrays_whose_values_are_not_adjacent():
    dst, src = _operands(4, 1)
    with pytest.raises(numba.core.errors.TypingError):
        _apply(dst[:, ::2], src, 0, 1, 0, 0, 0)
    with pytest.raises(numba.core.errors.TypingError):
        _apply(dst, src[::2], 0, 1, 0, 0, 0)


def test_a_pairs_scatter_is_vector_adds():
    """Both bodies' shares of a pair (forces._add_both) compile to ten
    ``<4 x double>`` adds and subtractions and no scalar ones: a change of the
    result groups or of A's columns that falls back to scalar adds keeps the
    results and loses the speed, so only this test notices."""

    @numba.njit
    def scatter(A, D, i, j, r, o):
        forces._add_both(A, D, i, j, forces.U0, r, o, forces.UGROUP)

    A = np.zeros((4, forces.N_ACC))
    D = np.zeros((4, 12))
    r = np.arange(forces.NROW * forces.BLK, dtype=float)
    scatter(A, D, forces.U(1), forces.U(2), r, forces._res_at(forces.U(3)))
    ir = "\n".join(scatter.inspect_llvm().values())
    body = ir[ir.index("define"):]
    assert len(re.findall(r"= f(?:add|sub) <4 x double>", body)) == 10
    assert not re.search(r"= f(?:add|sub) double", body)
    g = forces.URES + 4 * 3
    k = forces.UGROUP
    assert np.array_equal(A[1, 0:4], r[g:g + 4]) and np.array_equal(A[2, 0:4], -r[g:g + 4])
    assert np.array_equal(A[1, 4:8], r[g + forces.G_TI * k:g + forces.G_TI * k + 4])
    assert np.array_equal(D[2, 8:12], r[g + forces.G_D2J * k:g + forces.G_D2J * k + 4])
    for grp, col in ((forces.G_D0, 0), (forces.G_D1, 4)):   # the groups both bodies take, negated for j
        share = r[g + grp * k:g + grp * k + 4]
        assert np.array_equal(D[1, col:col + 4], share) and np.array_equal(D[2, col:col + 4], -share)
