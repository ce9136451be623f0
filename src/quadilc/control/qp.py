r"""Exact dense QP solver for small MPC problems, callable from numba code.

Solves

.. math::

    \min_z \tfrac12 z^\top H z + f^\top z \quad \text{s.t.} \quad A z \le b,

with :math:`H \in \mathbb{R}^{n\times n}` symmetric positive definite and
:math:`A \in \mathbb{R}^{m\times n}` fixed for a given controller (set up once with
:func:`setup_qp`), while :math:`f \in \mathbb{R}^n` and :math:`b \in \mathbb{R}^m` change every
control step.  Typical MPC size: ``n = 6`` (5 input moves + 1 slack), ``m = 10 ... 40``.

Method
------
Goldfarb–Idnani dual active-set method (Goldfarb & Idnani, "A numerically stable dual
method for solving strictly convex quadratic programs", Math. Prog. 27, 1983), the same
family as DAQP / quadprog.  With the Cholesky factor :math:`H = R^\top R` (``R`` upper) the
method starts from :math:`J_0 = R^{-1}` (so :math:`J_0^\top H J_0 = I`), i.e. it works in the
coordinates where the problem is a least-distance problem, and keeps a QR factorisation

.. math::

    J^\top N_W = \begin{bmatrix} R_W \\ 0 \end{bmatrix}, \qquad J = [J_1\; J_2],

of the normals :math:`N_W = -A_W^\top` of the working set ``W`` (``|W| = q <= n``), updated
with Givens rotations in :math:`O(n^2)` per added or dropped constraint.  Starting from
the unconstrained minimiser :math:`z_0 = -H^{-1} f` it repeatedly adds the most violated
constraint ``p`` (largest violation per unit row norm):

* primal step direction :math:`s = J_2 J_2^\top n_p`, dual direction
  :math:`r = R_W^{-1} J_1^\top n_p`;
* full step :math:`t_2 = -(b_p - a_p^\top z) / \lVert J_2^\top n_p \rVert^2`, partial step
  :math:`t_1 = \min_{r_j > 0} u_j / r_j`; if :math:`t_1 < t_2` constraint ``j`` leaves ``W``,
  otherwise ``p`` joins it;
* if ``n_p`` is linearly dependent on ``W`` (:math:`J_2^\top n_p \approx 0`) and no
  :math:`r_j > 0` exists, the problem is primal infeasible.

Every full step ends at the exact minimiser over its working set with non-negative
multipliers, so termination (no violated constraint) gives the constrained optimum to
rounding error; it is not a clipped unconstrained solution.  After each addition ``z``
and the multipliers are recomputed from the factorisation of the working set,

.. math::

    w = R_W^{-\top} b'_W,\quad g = J^\top f,\quad z = J_1 w - J_2 g_2,\quad
    \lambda_W = R_W^{-1}(w + g_1),\qquad b'_W = -b_W,

so no rounding accumulates over the step sequence and the result depends only on the
optimal active set.  The most common MPC case, no active constraint, is a fast path:
:math:`z_0` is computed (:math:`n^2` flops) and checked against ``A z <= b``
(:math:`mn` flops) before anything else.

Optional warm start (``warm_start=True``): the working set *and its factorisation* from
the previous solve are reused (they depend only on ``H``, ``A`` and the set, not on ``f``,
``b``); rows with negative multipliers are dropped until the start is dual feasible, then
the same iteration runs.  In receding-horizon MPC the previous active set is usually
optimal again and a solve costs one equality-QP solve plus one feasibility check.

Every solve that finds the optimum ends by recomputing it from a factorisation of the optimal
working set rebuilt in ascending row order, so the result depends on that set alone: warm and
cold starts give the same bits (the controllers' results do not depend on the solver's
history, which is what lets the learning layer linearize a step from any starting point).

Multipliers follow the usual sign convention
:math:`H z + f + A^\top \lambda = 0,\ \lambda \ge 0,\ \lambda_i (a_i^\top z - b_i) = 0`.

Usage
-----
From Python use :class:`DenseQP`.  From numba code pass a :class:`QPData` (built once in
Python with :func:`setup_qp`) to :func:`solve_qp_kernel`; the kernel does not allocate.
The workspace inside ``QPData`` is mutated by every solve, so one ``QPData`` must not be
used by two threads at the same time (make one per thread/controller).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

__all__ = [
    "QP_INFEASIBLE",
    "QP_MAX_ITER",
    "QP_NONFINITE",
    "QP_SOLVED",
    "DenseQP",
    "QPData",
    "QPSolution",
    "setup_qp",
    "free_derivative",
    "free_set_holds",
    "solution_derivative",
    "solve_qp_kernel",
]

#: Optimal solution found; ``z_out`` is the constrained minimiser.
QP_SOLVED = 1
#: ``A z <= b`` has no solution; ``z_out`` holds the last dual iterate (see kernel docs).
QP_INFEASIBLE = -1
#: Iteration limit hit (numerical cycling); ``z_out`` holds the last dual iterate.
QP_MAX_ITER = -2
#: ``f`` or ``b`` contains NaN/inf (or the solve overflowed); ``z_out`` is set to zeros.
QP_NONFINITE = -3

_SYM_RTOL = 1e-12


class QPData(NamedTuple):
    """Precomputed data and preallocated workspace for :func:`solve_qp_kernel`.

    Built by :func:`setup_qp`; ``n`` decision variables, ``m`` inequality rows.  The first
    four fields are constant; the workspace and output fields are overwritten by every
    solve (read them right after the call).  Matrices are stored in the orientation that
    makes the kernel's inner loops contiguous (they then vectorise).

    Attributes
    ----------
    At : (n, m) float64
        ``A^T`` for the constraints ``A z <= b`` (C-contiguous).
    Hinv : (n, n) float64
        ``H^{-1}`` (gives the unconstrained minimiser ``-H^{-1} f``).
    RinvT : (n, n) float64
        ``R^{-T}`` (lower triangular) with ``H = R^T R``; transpose of the initial basis
        ``J_0 = R^{-1}``.
    row_inv_norm : (m,) float64
        ``1 / ||a_i||_2`` (``1`` for an all-zero row); makes the choice of the most
        violated row and the feasibility tolerance invariant to row scaling.
    JT : (n, n) float64
        Workspace: transpose of the rotated basis ``J = R^{-1} Q``.
    R : (n, n) float64
        Workspace: upper-triangular factor ``R_W`` of the working-set normals (``q x q``
        leading block used).
    work : (7, max(n, m)) float64
        Workspace vectors (first ``n`` or ``m`` entries used): iterate ``z``,
        ``d = J^T n_p``, primal direction, dual direction ``r``, working-set multipliers
        ``u``, scratch, row values ``A z - b``.
    lam : (m,) float64
        Output: Lagrange multipliers ``lambda`` (zero outside the working set).
    active : (m,) bool
        Output: membership of each row in the final working set (rows held at equality
        with ``lambda_i >= 0``).
    wset : (n,) int64
        Output: row indices of the working set, first ``info[1]`` entries valid.
    info : (4,) int64
        Output: ``[iterations, working-set size q, status, updates]``; iterations
        counts constraint additions and removals (0 on the fast path); ``updates`` counts
        changes to the factorisation since it was last built from scratch (warm start).
    primal_tol : float
        A row counts as satisfied if its violation per unit row norm is at most
        ``primal_tol * (1 + |b_i| / ||a_i|| + max|z|)`` (relative to the problem scale,
        so rounding in ``a_i^T z`` never makes an active row look violated).
    dep_tol : float
        A new row is treated as linearly dependent on the working set if
        ``||J_2^T a_p|| <= dep_tol * ||J^T a_p||`` (i.e. relative to ``sqrt(a_p^T H^-1 a_p)``).
    max_iter : int
        Limit on additions + removals before returning :data:`QP_MAX_ITER`.
    warm_start : bool
        Seed each solve with the previous optimal working set (``wset[:info[1]]``) and
        its factorisation (``JT``, ``R``, valid because ``H`` and ``A`` are fixed)
        instead of starting from the unconstrained minimiser; pays off when consecutive
        problems have similar active sets (receding-horizon MPC).  The result is the same
        optimum either way.  Do not modify the workspace between warm-started solves.
    """

    At: np.ndarray
    Hinv: np.ndarray
    RinvT: np.ndarray
    row_inv_norm: np.ndarray
    JT: np.ndarray
    R: np.ndarray
    work: np.ndarray
    lam: np.ndarray
    active: np.ndarray
    wset: np.ndarray
    info: np.ndarray
    primal_tol: float
    dep_tol: float
    max_iter: int
    warm_start: bool


def _as_real_array(x: Any, name: str) -> np.ndarray:
    """``np.asarray(x, float64)`` with a ``ValueError`` naming the field on failure."""
    arr = np.asarray(x)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def setup_qp(
    H: np.ndarray,
    A: np.ndarray,
    *,
    primal_tol: float = 1e-12,
    dep_tol: float = 1e-10,
    max_iter: int | None = None,
    warm_start: bool = False,
) -> QPData:
    """Validate ``H`` and ``A`` and precompute the solver workspace.

    Parameters
    ----------
    H : (n, n) array_like
        Hessian; must be finite, symmetric to ``1e-12`` relative (max-norm) and positive
        definite.  It is symmetrised as ``(H + H^T) / 2`` before factorisation.
    A : (m, n) array_like
        Inequality matrix of ``A z <= b``; must be finite.  ``m = 0`` is allowed (the
        solver then returns ``-H^{-1} f``).  All-zero rows are allowed (they make the
        problem infeasible iff ``b_i < 0``).
    primal_tol, dep_tol, max_iter, warm_start
        See :class:`QPData`.  ``max_iter`` defaults to ``10 * (m + n) + 10``.

    Returns
    -------
    QPData
        Constant data and preallocated workspace.

    Raises
    ------
    ValueError
        Messages start with ``"H: "`` or ``"A: "`` naming the offending input (or the
        name of the offending keyword).
    """
    H_arr = _as_real_array(H, "H")
    if H_arr.ndim != 2 or H_arr.shape[0] != H_arr.shape[1] or H_arr.shape[0] == 0:
        raise ValueError(f"H: expected a non-empty square 2-D array, got shape {H_arr.shape}")
    if not np.all(np.isfinite(H_arr)):
        raise ValueError("H: contains non-finite entries")
    n = H_arr.shape[0]
    scale = float(np.max(np.abs(H_arr)))
    asym = float(np.max(np.abs(H_arr - H_arr.T)))
    if asym > _SYM_RTOL * scale:
        raise ValueError(
            f"H: not symmetric (max |H - H^T| = {asym:.3e} > {_SYM_RTOL:g} * max |H| = "
            f"{_SYM_RTOL * scale:.3e})"
        )
    H_sym = 0.5 * (H_arr + H_arr.T)
    try:
        L = np.linalg.cholesky(H_sym)  # H = L L^T, i.e. R = L^T
    except np.linalg.LinAlgError:
        raise ValueError("H: not positive definite (Cholesky factorisation failed)") from None
    if not np.all(np.isfinite(L)) or float(np.min(np.abs(np.diag(L)))) <= 0.0:
        raise ValueError("H: not positive definite (Cholesky factorisation failed)")
    # R^{-T} = L^{-1}; zero the strict upper part exactly so J_0 is exactly triangular.
    RinvT = np.tril(np.linalg.solve(L, np.eye(n)))
    Hinv = RinvT.T @ RinvT  # H^{-1} = R^{-1} R^{-T}
    Hinv = 0.5 * (Hinv + Hinv.T)
    if not (np.all(np.isfinite(RinvT)) and np.all(np.isfinite(Hinv))):
        raise ValueError("H: too ill-conditioned to invert")

    A_arr = _as_real_array(A, "A")
    if A_arr.ndim == 1 and A_arr.size == 0:
        A_arr = np.zeros((0, n))
    if A_arr.ndim != 2 or A_arr.shape[1] != n:
        raise ValueError(f"A: expected shape (m, {n}), got {A_arr.shape}")
    if not np.all(np.isfinite(A_arr)):
        raise ValueError("A: contains non-finite entries")
    m = A_arr.shape[0]
    norms = np.sqrt(np.sum(A_arr * A_arr, axis=1))
    row_inv_norm = 1.0 / np.where(norms > 0.0, norms, 1.0)

    if not (np.isfinite(primal_tol) and primal_tol >= 0.0):
        raise ValueError(f"primal_tol: expected a finite value >= 0, got {primal_tol}")
    if not (np.isfinite(dep_tol) and dep_tol >= 0.0):
        raise ValueError(f"dep_tol: expected a finite value >= 0, got {dep_tol}")
    iters = 10 * (m + n) + 10 if max_iter is None else int(max_iter)
    if iters < 1:
        raise ValueError(f"max_iter: expected >= 1, got {max_iter}")

    return QPData(
        At=np.ascontiguousarray(A_arr.T),
        Hinv=np.ascontiguousarray(Hinv),
        RinvT=np.ascontiguousarray(RinvT),
        row_inv_norm=np.ascontiguousarray(row_inv_norm, dtype=np.float64),
        JT=np.zeros((n, n)),
        R=np.zeros((n, n)),
        work=np.zeros((7, max(n, m))),
        lam=np.zeros(m),
        active=np.zeros(m, dtype=np.bool_),
        wset=np.zeros(n, dtype=np.int64),
        info=np.zeros(4, dtype=np.int64),
        primal_tol=float(primal_tol),
        dep_tol=float(dep_tol),
        max_iter=iters,
        warm_start=bool(warm_start),
    )


# --------------------------------------------------------------------------------------
# numba kernel
# --------------------------------------------------------------------------------------
# Compilation choices, all measured on n = 6, m = 31 (fast path ~85 ns from njit code):
# * _nrt=False: the kernel never allocates and never keeps a reference, so numba's
#   reference counting is pure overhead; with it on, every array pulled out of the
#   NamedTuple (or sliced from `work`) costs an atomic incref/decref pair that refcount
#   pruning cannot remove in a function with this much control flow (~300 ns per call,
#   more than the solve itself), and unboxing from Python is ~2x slower.  numba uses the
#   same flag for its own allocation-free helpers.  Callers may have NRT enabled.
# * inline="always" on the helpers: numba-IR inlining avoids passing ~10 array structs
#   per call.
# * error_model="numpy": float division by zero gives inf instead of raising, and avoids
#   zero-check branches in the hot loops.  No fastmath: results must be IEEE-reproducible.
# * Loops run over full, contiguous ranges where possible (A^T, J^T stored row-major):
#   with n ~ 6, variable-bound triangular loops are several times slower than dense ones.
_KERNEL_OPTS: dict[str, Any] = {"cache": True, "error_model": "numpy", "_nrt": False}
_HELPER_OPTS: dict[str, Any] = {**_KERNEL_OPTS, "inline": "always"}
# Warm start: working-set changes after which the kept factorisation is rebuilt.
_REFACTOR_EVERY = 64


@numba.njit(**_HELPER_OPTS)
def _most_violated(
    At: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    row_inv_norm: np.ndarray,
    active: np.ndarray,
    tol: float,
    slack: np.ndarray,
) -> int:
    """Index of the row with the largest normalised violation above tolerance, or -1.

    Writes ``A z - b`` into ``slack[:m]`` (column-oriented so the loop vectorises).
    """
    n, m = At.shape
    zmax = 0.0
    for j in range(n):
        az = abs(z[j])
        if az > zmax:
            zmax = az
    for i in range(m):
        slack[i] = -b[i]
    for j in range(n):
        zj = z[j]
        for i in range(m):
            slack[i] += At[j, i] * zj
    best = 0.0
    p = -1
    for i in range(m):
        v = slack[i] * row_inv_norm[i]  # distance outside the half-space (> 0: violated)
        if v > best and not active[i]:
            if v > tol * (1.0 + abs(b[i]) * row_inv_norm[i] + zmax):
                best = v
                p = i
    return p


@numba.njit(**_HELPER_OPTS)
def _add_constraint(JT: np.ndarray, R: np.ndarray, d: np.ndarray, q: int) -> None:
    """Append column ``d = J^T n_p`` to ``R`` (``q -> q+1``).

    Givens rotations zero ``d[q+1:]`` from the bottom; the same rotations applied to the
    rows of ``J^T`` keep ``J^T N_W = [R; 0]``.
    """
    n = JT.shape[0]
    for j in range(n - 1, q, -1):
        y = d[j]
        if y == 0.0:
            continue
        x = d[j - 1]
        h = np.sqrt(x * x + y * y)
        c = x / h
        s = y / h
        d[j - 1] = h
        d[j] = 0.0
        for i in range(n):
            t1 = JT[j - 1, i]
            t2 = JT[j, i]
            JT[j - 1, i] = c * t1 + s * t2
            JT[j, i] = c * t2 - s * t1
    for i in range(q + 1):
        R[i, q] = d[i]


@numba.njit(**_HELPER_OPTS)
def _drop_constraint(
    JT: np.ndarray,
    R: np.ndarray,
    u: np.ndarray,
    wset: np.ndarray,
    active: np.ndarray,
    k: int,
    q: int,
) -> None:
    """Remove working-set position ``k`` (``q -> q-1``).

    Deleting column ``k`` of ``R`` leaves an upper-Hessenberg tail; rotations of rows
    ``(j, j+1)`` restore the triangle and are mirrored on rows ``(j, j+1)`` of ``J^T``.
    """
    n = JT.shape[0]
    active[wset[k]] = False
    for j in range(k, q - 1):
        wset[j] = wset[j + 1]
        u[j] = u[j + 1]
        for i in range(j + 2):
            R[i, j] = R[i, j + 1]
    for j in range(k, q - 1):
        x = R[j, j]
        y = R[j + 1, j]
        if y == 0.0:
            continue
        h = np.sqrt(x * x + y * y)
        c = x / h
        s = y / h
        R[j, j] = h
        R[j + 1, j] = 0.0
        for col in range(j + 1, q - 1):
            t1 = R[j, col]
            t2 = R[j + 1, col]
            R[j, col] = c * t1 + s * t2
            R[j + 1, col] = c * t2 - s * t1
        for i in range(n):
            t1 = JT[j, i]
            t2 = JT[j + 1, i]
            JT[j, i] = c * t1 + s * t2
            JT[j + 1, i] = c * t2 - s * t1


@numba.njit(**_HELPER_OPTS)
def _row_in_basis(
    JT: np.ndarray, At: np.ndarray, p: int, q: int, tmp: np.ndarray, d: np.ndarray
) -> tuple[float, float]:
    """``d = J^T n_p`` with ``n_p = -a_p``; returns ``(||d||^2, ||d[q:]||^2)``.

    (G-I is written for rows ``n^T z >= b'``; here ``n = -a``, ``b' = -b``.)
    """
    n = JT.shape[0]
    for i in range(n):
        tmp[i] = -At[i, p]
    dn2 = 0.0
    d2n2 = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += JT[j, i] * tmp[i]
        d[j] = s
        if j < q:
            dn2 += s * s
        else:
            d2n2 += s * s
    return dn2 + d2n2, d2n2


@numba.njit(**_HELPER_OPTS)
def _eqp_solution(
    JT: np.ndarray,
    R: np.ndarray,
    wset: np.ndarray,
    q: int,
    f: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    u: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
) -> None:
    """Minimiser ``z`` and multipliers ``u`` of the QP with the working set as equalities.

    From the factorisation (see module docstring): ``w = R_W^{-T} b'_W`` (``b' = -b``),
    ``g = J^T f``, ``z = J_1 w - J_2 g_2``, ``u = R_W^{-1} (w + g_1)``.
    """
    n = JT.shape[0]
    for i in range(q):
        s = -b[wset[i]]
        for j in range(i):
            s -= R[j, i] * w[j]
        w[i] = s / R[i, i]
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += JT[j, i] * f[i]
        g[j] = s
    for i in range(n):
        z[i] = 0.0
    for j in range(n):
        cj = w[j] if j < q else -g[j]
        for i in range(n):
            z[i] += cj * JT[j, i]
    for i in range(q - 1, -1, -1):
        s = w[i] + g[i]
        for j in range(i + 1, q):
            s -= R[i, j] * u[j]
        u[i] = s / R[i, i]


@numba.njit(**_KERNEL_OPTS)
def solve_qp_kernel(data: QPData, f: np.ndarray, b: np.ndarray, z_out: np.ndarray) -> int:
    """Solve ``min 1/2 z^T H z + f^T z  s.t.  A z <= b`` exactly (dual active set).

    Parameters
    ----------
    data : QPData
        From :func:`setup_qp`; its workspace/output fields are overwritten.  If
        ``data.warm_start`` is true and the previous solve with this ``data`` returned
        :data:`QP_SOLVED`, its working set seeds this one (set ``data.info[1] = 0`` to
        force a cold start).
    f : (n,) float64
        Linear cost term.
    b : (m,) float64
        Right-hand side of ``A z <= b``.
    z_out : (n,) float64
        Receives the result.

    Returns
    -------
    int
        Status code:

        * :data:`QP_SOLVED` -- ``z_out`` is the constrained optimum, ``data.lam`` its
          multipliers, ``data.active`` / ``data.wset`` the optimal working set.
        * :data:`QP_INFEASIBLE` / :data:`QP_MAX_ITER` -- ``z_out`` is the last dual
          iterate: the minimiser of the QP restricted to the rows of the final working
          set (finite, satisfies those rows, but generally violates others).
        * :data:`QP_NONFINITE` -- ``f`` or ``b`` has NaN/inf (or the solve overflowed,
          ``|f|, |b| ~ 1e308``); ``z_out`` is all zeros, ``data.lam`` zero.

        ``data.info`` holds ``[iterations, working-set size, status]`` in every case.
        The kernel allocates nothing and does not validate shapes (use
        :class:`DenseQP` or check in the caller).
    """
    At = data.At
    Hinv = data.Hinv
    RinvT = data.RinvT
    row_inv_norm = data.row_inv_norm
    JT = data.JT
    R = data.R
    work = data.work
    z = work[0]
    d = work[1]
    sdir = work[2]
    r = work[3]
    u = work[4]
    tmp = work[5]
    slack = work[6]
    lam = data.lam
    active = data.active
    wset = data.wset
    info = data.info
    tol = data.primal_tol
    max_iter = data.max_iter
    n, m = At.shape
    dep_tol2 = data.dep_tol * data.dep_tol

    prev_q = info[1]
    warm = data.warm_start and info[2] == QP_SOLVED and prev_q > 0
    for i in range(m):
        lam[i] = 0.0
        active[i] = False
    info[0] = 0
    info[1] = 0
    info[2] = 0

    finite = True
    for i in range(n):
        if not np.isfinite(f[i]):
            finite = False
    for i in range(m):
        if not np.isfinite(b[i]):
            finite = False
    if not finite:
        for i in range(n):
            z_out[i] = 0.0
        info[2] = QP_NONFINITE
        return QP_NONFINITE

    q = 0
    it = 0
    # a solved solve leaves the canonical factorisation of its set (_canonical_solution)
    canonical = warm
    if warm:
        # J and R depend only on the working set (H, A are fixed), so the factorisation
        # left by the previous solve is valid as is.  It is rebuilt from scratch every
        # _REFACTOR_EVERY updates so rounding from the rotations cannot accumulate.
        if info[3] >= _REFACTOR_EVERY:
            canonical = False
            for i in range(n):
                for j in range(n):
                    JT[i, j] = RinvT[i, j]
            for k in range(prev_q):
                p = wset[k]
                dn2, d2n2 = _row_in_basis(JT, At, p, q, tmp, d)
                if d2n2 <= dep_tol2 * dn2:
                    continue
                _add_constraint(JT, R, d, q)
                wset[q] = p  # q <= k: in-place compaction
                q += 1
            info[3] = 0
        else:
            q = prev_q
        for k in range(q):
            active[wset[k]] = True
        # Drop rows with negative multipliers until the equality-constrained minimiser
        # is dual feasible: a valid starting pair (z, W) for the dual method, and in
        # receding-horizon MPC usually already the optimum.
        while True:
            _eqp_solution(JT, R, wset, q, f, b, z, u, d, tmp)
            kmin = -1
            umin = 0.0
            for j in range(q):
                if u[j] < umin:
                    umin = u[j]
                    kmin = j
            if kmin < 0:
                break
            _drop_constraint(JT, R, u, wset, active, kmin, q)
            q -= 1
            it += 1
        p = _most_violated(At, b, z, row_inv_norm, active, tol, slack)
    else:
        # Unconstrained minimiser z0 = -H^{-1} f.
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += Hinv[i, j] * f[j]
            z[i] = -s
        # Fast path: most MPC steps have no active constraint.
        p = _most_violated(At, b, z, row_inv_norm, active, tol, slack)
        if p < 0:
            status = QP_SOLVED
            for i in range(n):
                if not np.isfinite(z[i]):
                    status = QP_NONFINITE  # overflow (|f| ~ 1e308)
            for i in range(n):
                z_out[i] = z[i] if status == QP_SOLVED else 0.0
            info[2] = status
            return status
        for i in range(n):
            for j in range(n):
                JT[i, j] = RinvT[i, j]
        info[3] = 0

    status = QP_SOLVED
    while p >= 0:
        up = 0.0  # multiplier of the constraint p being added
        added = False
        while not added:
            if it >= max_iter:
                status = QP_MAX_ITER
                break
            it += 1
            dn2, d2n2 = _row_in_basis(JT, At, p, q, tmp, d)
            # Dual direction r = R_W^{-1} d_1 (back substitution).
            for i in range(q - 1, -1, -1):
                s = d[i]
                for j in range(i + 1, q):
                    s -= R[i, j] * r[j]
                r[i] = s / R[i, i]
            # Partial step: the first working-set multiplier to reach zero.
            t1 = np.inf
            kdrop = -1
            for j in range(q):
                if r[j] > 0.0:
                    t = u[j] / r[j]
                    if t < t1:
                        t1 = t
                        kdrop = j
            if d2n2 <= dep_tol2 * dn2:
                # n_p lies in the span of the working set: no primal move is possible;
                # shift multiplier weight to p until a working-set row can leave.
                if kdrop < 0:
                    status = QP_INFEASIBLE
                    break
                for j in range(q):
                    u[j] = max(u[j] - t1 * r[j], 0.0)
                up += t1
                _drop_constraint(JT, R, u, wset, active, kdrop, q)
                q -= 1
                continue
            # Primal direction sdir = J_2 d_2 (rows q.. of J^T), and full step length.
            for i in range(n):
                sdir[i] = 0.0
            for j in range(q, n):
                dj = d[j]
                for i in range(n):
                    sdir[i] += dj * JT[j, i]
            viol = -b[p]
            for i in range(n):
                viol += At[i, p] * z[i]
            t2 = max(viol / d2n2, 0.0)
            t = t2 if t2 <= t1 else t1
            for i in range(n):
                z[i] += t * sdir[i]
            for j in range(q):
                u[j] = max(u[j] - t * r[j], 0.0)
            up += t
            if t2 <= t1:
                _add_constraint(JT, R, d, q)
                wset[q] = p
                active[p] = True
                u[q] = up
                q += 1
                added = True
            else:
                _drop_constraint(JT, R, u, wset, active, kdrop, q)
                q -= 1
        if not added:
            break
        # After a full step, (z, u) is the minimiser of the equality QP on the working
        # set (G-I theory).  Recompute it exactly from the factorisation instead of
        # keeping the step-accumulated values: this removes drift (an equality written as
        # two opposite rows would otherwise look violated by rounding, and being exactly
        # dependent, trigger a false infeasibility exit) and is the final polish when
        # no violated row remains.  Rounding-level negative multipliers are clipped.
        _eqp_solution(JT, R, wset, q, f, b, z, u, d, tmp)
        for j in range(q):
            if u[j] < 0.0:
                u[j] = 0.0
        p = _most_violated(At, b, z, row_inv_norm, active, tol, slack)

    if status == QP_SOLVED and not (canonical and it == 0):
        # (a warm start that kept its set unchanged already solved with the canonical
        # factorisation, left by the previous solve: the same bits without the rebuild)
        _canonical_solution(data, f, b, q)
    for i in range(n):
        if not np.isfinite(z[i]):
            status = QP_NONFINITE  # overflow: never hand out inf/NaN
    if status == QP_NONFINITE:
        q = 0
        for i in range(n):
            z[i] = 0.0
        for i in range(m):
            active[i] = False
    for j in range(q):
        lam[wset[j]] = u[j]
    for i in range(n):
        z_out[i] = z[i]
    info[0] = it
    info[1] = q
    info[2] = status
    info[3] = 0 if status == QP_SOLVED else info[3] + it
    return status


@numba.njit(**_KERNEL_OPTS)
def solution_derivative(
    data: QPData, b: np.ndarray, df: np.ndarray, db: np.ndarray, steps: np.ndarray,
    dz: np.ndarray,
) -> bool:
    """Exact derivatives of the last solve's solution along changes of its data.

    With the optimal working set ``W`` held fixed the solution and its multipliers are
    affine in ``(f, b)`` (module docstring): ``dz = J_1 dw - J_2 J_2^T df`` and
    ``du = R_W^{-1} (dw + J_1^T df)`` with ``dw = -R_W^{-T} db_W`` (``dz = -H^{-1} df``
    when ``W`` is empty), read off the factorisation the solve left: no re-solve. Column
    ``c`` of ``df`` (n, d) and ``db`` (m, d) is one direction of change of the data; column
    ``c`` of ``dz`` (n, d) receives the solution's derivative along it. ``b`` is the
    right-hand side of that solve, ``data.work[0]`` its solution.

    Returns True when that is the QP's own derivative: the solve succeeded and the set
    stays optimal for every change ``t (df_c, db_c)`` with ``|t| <= steps[c]`` (no row
    in ``W`` whose multiplier reaches 0, no other row whose slack reaches 0, both being
    affine in ``t``; rows the direction does not move, like a slack bound sitting at 0,
    never count). False: a kink within that range, where the solution's slope is
    one-sided (a caller wanting it re-solves), or no solution (``dz`` is then the
    derivative for the set held fixed). Overwrites ``data.work[1:4]`` (scratch); a warm
    start is unaffected.
    """
    At, JT, R, wset, lam, active = data.At, data.JT, data.R, data.wset, data.lam, data.active
    z, g, w, du = data.work[0], data.work[1], data.work[2], data.work[3]
    n, m = At.shape
    solved = data.info[2] == QP_SOLVED
    q = data.info[1] if solved else 0
    zmax = 0.0
    lam_max = 0.0
    for j in range(n):
        zmax = max(zmax, abs(z[j]))
    for i in range(m):
        lam_max = max(lam_max, lam[i])
    stable = solved
    for c in range(df.shape[1]):
        if q == 0:
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s -= data.Hinv[i, j] * df[j, c]
                dz[i, c] = s
        else:
            for j in range(n):
                s = 0.0
                for i in range(n):
                    s += JT[j, i] * df[i, c]
                g[j] = s
            for i in range(q):
                s = -db[wset[i], c]
                for j in range(i):
                    s -= R[j, i] * w[j]
                w[i] = s / R[i, i]
            for i in range(n):
                dz[i, c] = 0.0
            for j in range(n):
                cj = w[j] if j < q else -g[j]
                for i in range(n):
                    dz[i, c] += cj * JT[j, i]
            for i in range(q - 1, -1, -1):
                s = w[i] + g[i]
                for j in range(i + 1, q):
                    s -= R[i, j] * du[j]
                du[i] = s / R[i, i]
            for i in range(q):  # a multiplier reaching 0: the row would leave the set
                tol = data.primal_tol * (1.0 + lam_max)
                if lam[wset[i]] + tol <= steps[c] * abs(du[i]):
                    stable = False
        if not stable:
            continue
        for i in range(m):  # a slack reaching 0: the row would join the set
            if active[i]:
                continue
            s = b[i]
            ds = db[i, c]
            for j in range(n):
                s -= At[j, i] * z[j]
                ds -= At[j, i] * dz[j, c]
            tol = data.primal_tol * (1.0 + abs(b[i]) * data.row_inv_norm[i] + zmax)
            if s * data.row_inv_norm[i] + tol <= steps[c] * abs(ds) * data.row_inv_norm[i]:
                stable = False
    return stable


@numba.njit(**_KERNEL_OPTS)
def free_derivative(data: QPData, df: np.ndarray, db: np.ndarray, dz: np.ndarray,
                    rates: np.ndarray) -> None:
    """:func:`solution_derivative`'s tables for the empty working set, for data that move
    along fixed directions (``df`` (n, d), ``db`` (m, d), as a caller with constant
    slopes has): ``dz = -H^{-1} df`` (n, d), the same bits as that function computes, and
    ``rates`` (m, d) the rate ``|db - A dz| / ||a_i||`` at which each row's normalised
    slack moves along each direction. With them :func:`free_set_holds` checks a solve
    that ended with no active row in O(m n) instead of O(m n d)."""
    At = data.At
    n, m = At.shape
    for c in range(df.shape[1]):
        for i in range(n):
            s = 0.0
            for j in range(n):
                s -= data.Hinv[i, j] * df[j, c]
            dz[i, c] = s
        for i in range(m):
            ds = db[i, c]
            for j in range(n):
                ds -= At[j, i] * dz[j, c]
            rates[i, c] = abs(ds) * data.row_inv_norm[i]


@numba.njit(**_KERNEL_OPTS)
def free_set_holds(data: QPData, b: np.ndarray, rates: np.ndarray, steps: np.ndarray) -> bool:
    """:func:`solution_derivative`'s verdict for a solve that ended with no active row,
    from :func:`free_derivative`'s ``rates``: True when the solve succeeded with the set
    empty and no row's slack reaches 0 for a change ``t`` of the data along direction
    ``c`` with ``|t| <= steps[c]`` (so the derivative is the table's ``dz``). False
    otherwise (a set that is not empty: call :func:`solution_derivative`)."""
    if data.info[2] != QP_SOLVED or data.info[1] != 0:
        return False
    At, z = data.At, data.work[0]
    n, m = At.shape
    zmax = 0.0
    for j in range(n):
        zmax = max(zmax, abs(z[j]))
    for i in range(m):
        s = b[i]
        for j in range(n):
            s -= At[j, i] * z[j]
        rinv = data.row_inv_norm[i]
        tol = data.primal_tol * (1.0 + abs(b[i]) * rinv + zmax)
        for c in range(rates.shape[1]):
            if s * rinv + tol <= steps[c] * rates[i, c]:
                return False
    return True


# Not inlined: inlined into the kernel it made every cold solve ~70 % slower (measured).
@numba.njit(**_KERNEL_OPTS)
def _canonical_solution(data: QPData, f: np.ndarray, b: np.ndarray, q: int) -> None:
    """Recompute the optimum from a factorisation of the optimal working set rebuilt in
    ascending row order, into ``data.work[0]`` (z) and ``data.work[4]`` (multipliers).

    The factorisation a solve ends with depends on the order rows entered and left the
    working set, so a warm and a cold start (or two warm starts from different histories)
    would round differently; rebuilt canonically, the result depends on the optimal set
    alone: bit for bit the same however it was found. Costs one Givens sweep per active row.
    """
    JT, R, wset, work = data.JT, data.R, data.wset, data.work
    z, d, u, tmp = work[0], work[1], work[4], work[5]
    n = JT.shape[0]
    if q == 0:
        for i in range(n):  # the unconstrained minimiser, as the fast path computes it
            s = 0.0
            for j in range(n):
                s += data.Hinv[i, j] * f[j]
            z[i] = -s
        return
    for i in range(1, q):  # insertion sort of the working set (q <= n is small)
        v = wset[i]
        j = i - 1
        while j >= 0 and wset[j] > v:
            wset[j + 1] = wset[j]
            j -= 1
        wset[j + 1] = v
    for i in range(n):
        for j in range(n):
            JT[i, j] = data.RinvT[i, j]
    for k in range(q):
        _row_in_basis(JT, data.At, wset[k], k, tmp, d)
        _add_constraint(JT, R, d, k)
    _eqp_solution(JT, R, wset, q, f, b, z, u, d, tmp)
    for j in range(q):
        if u[j] < 0.0:
            u[j] = 0.0


# --------------------------------------------------------------------------------------
# Python wrapper
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class QPSolution:
    """Result of :meth:`DenseQP.solve`.

    Attributes
    ----------
    z : (n,) float64
        Minimiser (or the documented fallback if ``status != QP_SOLVED``).
    status : int
        One of :data:`QP_SOLVED`, :data:`QP_INFEASIBLE`, :data:`QP_MAX_ITER`,
        :data:`QP_NONFINITE`.
    active : (m,) bool
        Rows in the solver's final working set: ``a_i^T z = b_i`` (to rounding) with
        ``lam_i >= 0``.
    lam : (m,) float64
        Lagrange multipliers, ``H z + f + A^T lam = 0``; zero for inactive rows.
    iterations : int
        Active-set changes (additions + removals); 0 if the unconstrained minimiser
        was feasible.
    """

    z: np.ndarray
    status: int
    active: np.ndarray
    lam: np.ndarray
    iterations: int

    @property
    def ok(self) -> bool:
        """``True`` iff ``status == QP_SOLVED``."""
        return self.status == QP_SOLVED

    @classmethod
    def _fast(
        cls, z: np.ndarray, status: int, active: np.ndarray, lam: np.ndarray, iterations: int
    ) -> QPSolution:
        # The generated frozen __init__ does one object.__setattr__ per field (~0.5 us
        # in total, a quarter of a solve); filling __dict__ directly gives the same
        # object in ~0.15 us.  Only used with already-validated values.
        obj = object.__new__(cls)
        d = obj.__dict__
        d["z"] = z
        d["status"] = status
        d["active"] = active
        d["lam"] = lam
        d["iterations"] = iterations
        return obj


_F64 = np.dtype(np.float64)
_UNIT_STRIDE = (8,)


def _as_vector(x: Any, size: int, name: str) -> np.ndarray:
    """Return ``x`` as a C-contiguous float64 vector of length ``size``.

    Raises ``ValueError("<name>: expected shape (size,), got ...")`` otherwise.
    """
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == (size,) and x.strides == (8,):
        return x  # fast path: no copy
    arr = np.asarray(x)
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    return np.array(arr, dtype=np.float64, order="C", copy=True)


class DenseQP:
    """Python convenience wrapper around :func:`setup_qp` / :func:`solve_qp_kernel`.

    ``DenseQP(H, A)`` factorises once; ``solve(f, b)`` then solves
    ``min 1/2 z^T H z + f^T z s.t. A z <= b`` for new ``f`` (n,) and ``b`` (m,).
    Not thread-safe (the workspace is shared); use one instance per thread.
    ``warm_start=True`` seeds each solve with the previous optimal working set and its
    factorisation (same optimum, fewer iterations on slowly varying MPC data).
    ``data`` is the :class:`QPData` to hand to numba code.

    The compiled kernel is called through its specialised entry point, which skips
    numba's per-call argument type resolution (about 1 microsecond for a NamedTuple).
    """

    def __init__(
        self,
        H: np.ndarray,
        A: np.ndarray,
        *,
        primal_tol: float = 1e-12,
        dep_tol: float = 1e-10,
        max_iter: int | None = None,
        warm_start: bool = False,
    ) -> None:
        self.data: QPData = setup_qp(
            H, A, primal_tol=primal_tol, dep_tol=dep_tol, max_iter=max_iter, warm_start=warm_start
        )
        self.H: np.ndarray = np.array(H, dtype=np.float64)
        self.A: np.ndarray = np.ascontiguousarray(self.data.At.T)
        self.n: int = self.data.At.shape[0]
        self.m: int = self.data.At.shape[1]
        self._fshape = (self.n,)
        self._bshape = (self.m,)
        f0 = np.zeros(self.n)
        b0 = np.zeros(self.m)
        z0 = np.zeros(self.n)
        solve_qp_kernel(self.data, f0, b0, z0)  # compile or load from cache
        self.data.info[:] = 0  # forget the dummy solve (no warm start from it)
        self._entry: Any = solve_qp_kernel
        sig = tuple(solve_qp_kernel.typeof_pyval(a) for a in (self.data, f0, b0, z0))
        cres = solve_qp_kernel.overloads.get(sig)
        entry = getattr(cres, "entry_point", None)
        if entry is not None:
            self._entry = entry

    def solve(self, f: np.ndarray, b: np.ndarray) -> QPSolution:
        """Solve for linear cost ``f`` (n,) and right-hand side ``b`` (m,).

        Raises ``ValueError("f: expected shape (n,), got ...")`` (likewise ``b``) on a
        shape mismatch.  Non-finite values are not an error: they give
        ``status == QP_NONFINITE`` and ``z == 0``.  The returned arrays are fresh copies.
        """
        # The exact-type checks double as the safety condition for calling the compiled
        # entry point directly (it trusts the argument types it was specialised for).
        if not (type(f) is np.ndarray and f.dtype is _F64 and f.shape == self._fshape):
            f = _as_vector(f, self.n, "f")
        elif f.strides != _UNIT_STRIDE:
            f = np.ascontiguousarray(f)
        if not (type(b) is np.ndarray and b.dtype is _F64 and b.shape == self._bshape):
            b = _as_vector(b, self.m, "b")
        elif b.strides != _UNIT_STRIDE:
            b = np.ascontiguousarray(b)
        z = np.empty(self.n)
        data = self.data
        status = self._entry(data, f, b, z)
        return QPSolution._fast(z, status, data.active.copy(), data.lam.copy(), data.info.item(0))

    def objective(self, z: np.ndarray, f: np.ndarray) -> float:
        """Cost ``1/2 z^T H z + f^T z`` (for diagnostics)."""
        zv = np.asarray(z, dtype=np.float64)
        return float(0.5 * zv @ self.H @ zv + np.asarray(f, dtype=np.float64) @ zv)
