"""Projection of the non-minimal model onto minimal coordinates (thesis 2.2.3-2.2.5).

Given the non-minimal model ``M(rho) rho_dd + C(rho, rho_d) rho_d + g(rho) = tau_rho + D^T lambda``
and a matrix ``A`` whose columns span the null space of the constraint Jacobian D
(``rho_d = A u``), premultiplying by ``A^T`` removes the constraint forces::

    (A^T M A) u_d + A^T (M A_dot + C A) u + A^T g = A^T tau_rho

With ``A = S`` (u = chi_dot) this is the pose-space model (2.33-2.35); with ``A = R``
(u = q_dot) the joint-space model (2.24-2.26).  The same kernel serves both and every
robot; it is written with explicit loops because the matrices are tiny (at most 9x6)
and numba compiles loops to straight-line code.
"""
from __future__ import annotations

import numpy as np

from ._jit import njit


@njit(cache=True)
def project(A, A_dot, M, C, g):
    """Return ``(A^T M A, A^T (M A_dot + C A), A^T g)``.

    Shapes: A, A_dot (m, n); M, C (m, m); g (m,).  Output (n, n), (n, n), (n,).
    """
    m, n = A.shape
    # W = M A_dot + C A  and  MA = M A   (m, n)
    MA = np.zeros((m, n))
    W = np.zeros((m, n))
    for i in range(m):
        for k in range(m):
            mik = M[i, k]
            cik = C[i, k]
            if mik == 0.0 and cik == 0.0:
                continue
            for j in range(n):
                MA[i, j] += mik * A[k, j]
                W[i, j] += mik * A_dot[k, j] + cik * A[k, j]
    Mm = np.zeros((n, n))
    Cm = np.zeros((n, n))
    gm = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[k, i] * g[k]
        gm[i] = acc
        for j in range(n):
            a1 = 0.0
            a2 = 0.0
            for k in range(m):
                a1 += A[k, i] * MA[k, j]
                a2 += A[k, i] * W[k, j]
            Mm[i, j] = a1
            Cm[i, j] = a2
    return Mm, Cm, gm


@njit(cache=True)
def joint_from_pose(J_A, J_A_inv_dot, Ms, Cs, gs):
    """Joint-space terms from pose-space terms using rho_dot = S J_A q_dot.

    With ``J_A_dot = -J_A (d/dt J_A^{-1}) J_A``::

        Mr = J_A^T Ms J_A,   Cr = J_A^T (Ms J_A_dot + Cs J_A),   gr = J_A^T gs
    """
    JAd = -matmul(matmul(J_A, J_A_inv_dot), J_A)
    JAT = J_A.T.copy()
    Mr = matmul(matmul(JAT, Ms), J_A)
    Cr = matmul(JAT, matmul(Ms, JAd) + matmul(Cs, J_A))
    gr = matvec(JAT, gs)
    return Mr, Cr, gr


@njit(cache=True)
def matmul(A, B):
    """A @ B for small matrices (no BLAS call, no contiguity requirement)."""
    n, k = A.shape
    m = B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            for j in range(m):
                out[i, j] += a * B[p, j]
    return out


@njit(cache=True)
def row_dot(A, i, x):
    """Row i of A times x, summed from 0.0 in column order: entry i of :func:`matvec`.

    For kernels that need A x one entry at a time without allocating the vector."""
    acc = 0.0
    for p in range(A.shape[1]):
        acc += A[i, p] * x[p]
    return acc


@njit(cache=True)
def matvec(A, x):
    """A @ x for small matrices (no BLAS call, no contiguity requirement)."""
    n = A.shape[0]
    out = np.zeros(n)
    for i in range(n):
        out[i] = row_dot(A, i, x)
    return out


@njit(cache=True)
def solve_small(A, b):
    """Solve A x = b by Gaussian elimination with partial pivoting.

    Returns (ok, x); ok is False when a pivot is below 1e-14 times the
    largest entry (singular matrix).  Meant for n <= 9 inside compiled kernels.
    """
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            v = abs(M[i, j])
            if v > scale:
                scale = v
    if scale == 0.0:
        return False, x
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            v = abs(M[r, col])
            if v > best:
                best = v
                piv = r
        if best <= 1e-14 * scale:
            return False, x
        if piv != col:
            for j in range(n):
                tmp = M[col, j]
                M[col, j] = M[piv, j]
                M[piv, j] = tmp
            tmp = x[col]
            x[col] = x[piv]
            x[piv] = tmp
        inv = 1.0 / M[col, col]
        for r in range(col + 1, n):
            f = M[r, col] * inv
            if f != 0.0:
                for j in range(col, n):
                    M[r, j] -= f * M[col, j]
                x[r] -= f * x[col]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= M[i, j] * x[j]
        x[i] = acc / M[i, i]
    return True, x


@njit(cache=True)
def inverse_small(A):
    """Gauss-Jordan inverse with partial pivoting: (ok, A^{-1}).

    ok is False when a pivot is below 1e-14 times the largest entry.  Meant for n <= 9
    inside compiled kernels."""
    n = A.shape[0]
    M = A.copy()
    X = np.eye(n)
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(M[i, j]))
    if not (scale > 0.0):
        return False, X
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                piv = r
        if not (best > 1e-14 * scale):
            return False, X
        if piv != col:
            for j in range(n):
                M[col, j], M[piv, j] = M[piv, j], M[col, j]
                X[col, j], X[piv, j] = X[piv, j], X[col, j]
        inv = 1.0 / M[col, col]
        for j in range(n):
            M[col, j] *= inv
            X[col, j] *= inv
        for r in range(n):
            if r != col:
                f = M[r, col]
                if f != 0.0:
                    for j in range(n):
                        M[r, j] -= f * M[col, j]
                        X[r, j] -= f * X[col, j]
    return True, X

