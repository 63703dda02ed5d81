"""An exact solver for small box-constrained convex QPs: ``min 1/2 x'Hx + f'x  s.t.  lb <= x <= ub``.

``H`` must be symmetric positive definite (the condensed MPC Hessians are: ``R > 0``). The method is the
primal active-set method (Nocedal & Wright, Algorithm 16.3) specialised to bounds:

1. solve the unconstrained problem by Cholesky; if it is inside the box, it is the answer;
2. otherwise clip it into the box and fix the clipped variables at their bounds (working set);
3. minimize over the free variables with the fixed ones held (a Cholesky solve of the free block); if that
   point leaves the box, step to the first bound it crosses and fix that variable; if it is inside, check
   the multipliers of the fixed variables (``g_i >= 0`` at a lower bound, ``g_i <= 0`` at an upper one with
   ``g = Hx + f``) and free the most negative one; stop when all multipliers have the right sign.

Each iteration solves a linear system exactly, so the result is the QP's solution to rounding error, with
no tolerance to tune (contrast OSQP, whose answer depends on ``eps_abs``/``eps_rel``). Strict convexity makes
the objective decrease and the method end in finitely many steps; a guard of ``10 n + 10`` iterations returns
``-1`` (the caller counts it as a fallback and uses the feasible iterate).

QPs with one Hessian share its factorization: the x and y problems of the planar MPC are one
:func:`solve_box_qps` call with one factor, and when the unconstrained minimizer lies inside the box (the usual
case) a solve costs two triangular solves.

The flight kernel calls one solver for all three QPs of a control period, :func:`solve_box_qps`: for the x and
y problems of the planar MPC together (one Hessian, one factor), and for the altitude problem alone. It factors the
Hessian itself, with the forward substitutions folded into the factorization (:func:`factor_and_forward`): both are
chains of square roots and divisions, and the solve's next row can start as soon as the factor's next column is
known (the same operations in the same order as :func:`cholesky` then :func:`cholesky_solve`, so the same bits).
One solver instead of two is one kernel less to compile on a cold start (:func:`solve_box_qp_factored`, the
single-QP solver, is what :func:`solve_box_qp` and the tests use; the pair solver's results are its results, bit
for bit). What every QP runs (the triangular solves, the clipping into the box) is inlined into it; the active-set
iterations (:func:`active_set`, needed only when a bound is hit) are a function of their own, called only then,
after the first iteration has run inline for the usual faces (:func:`face_step`: one free variable or none). The
arithmetic is the same either way (no ``fastmath``), so the split changes no bit.
"""

from __future__ import annotations

import math

import numpy as np

from quadmpc_env._jit import inline_kernel, kernel
from quadmpc_env._scalar import clip
from quadmpc_env._types import FloatArray, IntArray

#: The vectors of one QP as :func:`solve_box_qps` takes them (rows of a (5, n) array): linear term, lower and
#: upper bound, the solution and the unconstrained minimizer (both written).
QP_ROWS: tuple[str, ...] = ("f", "lb", "ub", "solution", "unconstrained")
_F = QP_ROWS.index("f")
_LB = QP_ROWS.index("lb")
_UB = QP_ROWS.index("ub")
_X = QP_ROWS.index("solution")
_Y0 = QP_ROWS.index("unconstrained")

# Multipliers above -MULT_TOL * (1 + |g|max) count as non-negative (protects against freeing a variable on
# a rounding-level negative multiplier; it changes nothing at the 1e-12 level).
MULT_TOL = 1e-12


@kernel
def cholesky(A: FloatArray, n: int, L: FloatArray) -> bool:
    """Factor ``A[:n, :n] = L L'`` into the lower triangle of ``L``. False if ``A`` is not positive definite."""
    for j in range(n):  # noqa: SIM110  (a kernel: no generators without numba's runtime)
        if cholesky_column(A, n, L, j) == 0.0:
            return False
    return True


@inline_kernel
def cholesky_column(A: FloatArray, n: int, L: FloatArray, j: int) -> float:
    """Column j of :func:`cholesky`'s factor into ``L`` (columns < j already there); returns ``L[j, j]``, or 0.0,
    with the column left unwritten, when ``A`` is not positive definite."""
    s = A[j, j]
    for k in range(j):
        s -= L[j, k] * L[j, k]
    if s <= 0.0:
        return 0.0
    ljj = math.sqrt(s)
    L[j, j] = ljj
    for i in range(j + 1, n):
        t = A[i, j]
        for k in range(j):
            t -= L[i, k] * L[j, k]
        L[i, j] = t / ljj
    return ljj


@inline_kernel
def cholesky_solve(L: FloatArray, b: FloatArray, sign: float, n: int, y: FloatArray) -> None:
    """Solve ``L L' y = sign * b`` (first ``n`` entries) by forward and back substitution. ``sign`` is 1.0 or
    -1.0, both exact: ``sign = -1.0`` with ``b = f`` is the unconstrained minimizer ``y = -H^{-1} f`` without a
    buffer for ``-f``."""
    for i in range(n):
        t = sign * b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, n):
            t -= L[k, i] * y[k]
        y[i] = t / L[i, i]


@inline_kernel
def factor_and_forward(
    A: FloatArray,
    n: int,
    L: FloatArray,
    b1: FloatArray,
    b2: FloatArray,
    sign: float,
    pair: bool,
    y1: FloatArray,
    y2: FloatArray,
) -> bool:
    """:func:`cholesky` of ``A[:n, :n]`` into ``L``, with the forward halves of the solves ``L L' y = sign * b`` (``L z
    = sign * b1`` into ``y1``, and with ``pair`` ``L z = sign * b2`` into ``y2`` too) folded in; False if ``A`` is not
    positive definite. ``sign`` is 1.0 or -1.0, both exact (-1.0 with ``b = f``: the unconstrained minimizers).

    Row j of the forward substitution needs rows <= j of ``L`` only, so it is solved as soon as column j is known:
    it runs while the factorization waits on its next square root and divisions instead of after it (the solves are
    chains of divisions, as the factorization is). Each entry is computed by the same operations in the same order
    as :func:`cholesky` and then the forward half of :func:`cholesky_solve`: the same bits.
    """
    for j in range(n):
        ljj = cholesky_column(A, n, L, j)
        if ljj == 0.0:
            return False
        if pair:  # two independent chains in one pass: each hides the other's division latency
            t1 = sign * b1[j]
            t2 = sign * b2[j]
            for k in range(j):
                t1 -= L[j, k] * y1[k]
                t2 -= L[j, k] * y2[k]
            y1[j] = t1 / ljj
            y2[j] = t2 / ljj
        else:
            t1 = sign * b1[j]
            for k in range(j):
                t1 -= L[j, k] * y1[k]
            y1[j] = t1 / ljj
    return True


@inline_kernel
def back_substitute(L: FloatArray, n: int, pair: bool, y1: FloatArray, y2: FloatArray) -> None:
    """The back halves of the solves :func:`factor_and_forward` began: ``L' y = z`` in place, for ``y1`` and with
    ``pair`` for ``y2`` too (in one pass); the operations of :func:`cholesky_solve`'s back half."""
    for i in range(n - 1, -1, -1):
        t1 = y1[i]
        if pair:
            t2 = y2[i]
            for k in range(i + 1, n):
                t1 -= L[k, i] * y1[k]
                t2 -= L[k, i] * y2[k]
            y2[i] = t2 / L[i, i]
        else:
            for k in range(i + 1, n):
                t1 -= L[k, i] * y1[k]
        y1[i] = t1 / L[i, i]


@kernel
def solve_box_qp_factored(
    H: FloatArray,
    L: FloatArray,
    factored: bool,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x: FloatArray,
    work: FloatArray,
    mwork: FloatArray,
    iwork: IntArray,
) -> int:
    """Solve the box QP into ``x`` given ``L = cholesky(H)``; returns the number of linear solves, or -1.

    Two QPs with one Hessian (the x and y problems of the planar MPC) share one factorization: the
    unconstrained minimizer costs two triangular solves, and when it lies inside the box (the usual case)
    that is the whole solve. ``factored`` is :func:`cholesky`'s verdict (False: ``H`` not positive definite;
    ``x`` then gets the feasible point nearest 0). ``L`` is only read, so it can be shared.

    ``-1`` means the iteration guard was hit or ``H`` was not positive definite; ``x`` then holds a
    feasible point (the clipped unconstrained solution or the last iterate).

    Args:
        H: (n, n) SPD. L: its Cholesky factor. f, lb, ub: (n,), ``lb <= ub``.
        x: (n,) output.
        work: (3, n) and mwork: (2, n, n) float scratch. iwork: (2n,) int scratch.
    """
    n = f.shape[0]
    if not factored:
        return _not_positive_definite(lb, ub, x)
    y = work[1]
    cholesky_solve(L, f, -1.0, n, y)
    return solve_box_qp_from(H, y, f, lb, ub, x, work, mwork, iwork)


@inline_kernel
def _not_positive_definite(lb: FloatArray, ub: FloatArray, x: FloatArray) -> int:
    for i in range(x.shape[0]):
        x[i] = clip(0.0, lb[i], ub[i])
    return -1


@kernel
def solve_box_qps(
    H: FloatArray,
    L: FloatArray,
    qs: FloatArray,
    work: FloatArray,
    mwork: FloatArray,
    iwork: IntArray,
) -> tuple[int, int]:
    """One or two box QPs with one Hessian ``H``: ``qs`` is (m, 5, n), m = 2 for the planar MPC's x and y problems,
    m = 1 for the altitude MPC's problem; each ``qs[j]`` has the rows of :data:`QP_ROWS`. ``H`` is factored into
    ``L`` here (:func:`cholesky`'s factor, bit for bit).

    The factorization and the unconstrained minimizers' triangular solves share one pass
    (:func:`factor_and_forward`, then :func:`back_substitute`); each QP then continues as
    :func:`solve_box_qp_from` does, with the first active-set iteration inline for the usual faces
    (:func:`face_step`, the same arithmetic).
    Returns the solve counts of ``qs[0]`` and ``qs[m - 1]`` (-1: see :func:`solve_box_qp_factored`); the results
    are those of :func:`cholesky` and :func:`solve_box_qp_factored` calls, bit for bit.
    """
    m = qs.shape[0]
    q1 = qs[0]
    q2 = qs[m - 1]
    n = qs.shape[2]
    pair = m == 2
    if not factor_and_forward(H, n, L, q1[_F], q2[_F], -1.0, pair, q1[_Y0], q2[_Y0]):
        for j in range(m):
            _not_positive_definite(qs[j, _LB], qs[j, _UB], qs[j, _X])
        return -1, -1
    back_substitute(L, n, pair, q1[_Y0], q2[_Y0])
    s1 = 1
    s2 = 1
    for j in range(m):  # one copy to compile, not two
        q = qs[j]
        if clip_to_box(q[_Y0], q[_LB], q[_UB], q[_X], iwork):
            continue
        # a bound is hit: the active-set method's first iteration on the clipped face, written here for the usual
        # faces (one free variable or none); the iterations continue in active_set when it does not end there
        sj = face_step(H, q[_F], q[_LB], q[_UB], q[_X], iwork[:n], work[2])
        if sj == 0:
            sj = active_set(H, q[_F], q[_LB], q[_UB], q[_X], work, mwork, iwork)
        if j == 0:
            s1 = sj
        if j == m - 1:
            s2 = sj
    return s1, s2


@inline_kernel
def face_step(
    H: FloatArray, f: FloatArray, lb: FloatArray, ub: FloatArray, x: FloatArray, face: IntArray, g: FloatArray
) -> int:
    """:func:`active_set`'s first iteration from the clipped point ``x`` on its face ``face`` (:func:`clip_to_box`)
    when it has at most one free variable: the same operations, so the same result bit for bit when that iteration
    ends the method (returns its solve count, 1 or 2); 0 when it does not (the free variable leaves the box, a
    multiplier has the wrong sign, or more variables are free), ``x`` then left as it was."""
    n = f.shape[0]
    free = -1
    nfree = 0
    for i in range(n):
        if face[i] == 0:
            free = i
            nfree += 1
    if nfree > 1:
        return 0
    clipped = 0.0
    if free >= 0:
        t = -f[free]
        for j in range(n):
            if face[j] != 0:
                t -= H[free, j] * x[j]
        s = H[free, free]
        if s <= 0.0:
            return 0
        ljj = math.sqrt(s)
        y = t / ljj / ljj
        if y < lb[free] or y > ub[free]:
            return 0
        clipped = x[free]
        x[free] = y
    if worst_multiplier(H, f, x, face, g) >= 0:
        if free >= 0:
            x[free] = clipped
        return 0
    return 1 if free < 0 else 2


@inline_kernel
def worst_multiplier(H: FloatArray, f: FloatArray, x: FloatArray, state: IntArray, g: FloatArray) -> int:
    """The multipliers of the fixed variables at ``x`` (``g = Hx + f`` into ``g``; ``g_i`` at a lower bound, ``-g_i``
    at an upper one, ``state`` as :func:`clip_to_box` writes it): the variable whose multiplier is the most negative
    beyond the tolerance (:data:`MULT_TOL`), or -1 when every sign is right (``x`` minimizes the QP)."""
    n = f.shape[0]
    gmax = 0.0
    for i in range(n):
        t = f[i]
        for j in range(n):
            t += H[i, j] * x[j]
        g[i] = t
        if abs(t) > gmax:
            gmax = abs(t)
    worst = -1
    worst_val = -MULT_TOL * (1.0 + gmax)
    for i in range(n):
        if state[i] == -1:
            lam = g[i]
        elif state[i] == 1:
            lam = -g[i]
        else:
            continue
        if lam < worst_val:
            worst_val = lam
            worst = i
    return worst


@inline_kernel
def solve_box_qp_from(
    H: FloatArray,
    y0: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x: FloatArray,
    work: FloatArray,
    mwork: FloatArray,
    iwork: IntArray,
) -> int:
    """The box QP from its unconstrained minimizer ``y0``: clip, then the active-set iterations if a bound is hit.

    Returns the number of linear solves (counting the one that gave ``y0``), or -1 (see
    :func:`solve_box_qp_factored`). ``y0`` may be a row of ``work``.
    """
    if clip_to_box(y0, lb, ub, x, iwork):
        return 1
    return active_set(H, f, lb, ub, x, work, mwork, iwork)


@inline_kernel
def clip_to_box(y0: FloatArray, lb: FloatArray, ub: FloatArray, x: FloatArray, iwork: IntArray) -> bool:
    """``x = clip(y0, lb, ub)``, the bound each entry is at in ``iwork[:n]`` (0 free, -1 lower, +1 upper); True
    when nothing was clipped (``y0`` is the QP's solution)."""
    inside = True
    for i in range(x.shape[0]):
        v = y0[i]
        if v < lb[i]:
            x[i] = lb[i]
            iwork[i] = -1
            inside = False
        elif v > ub[i]:
            x[i] = ub[i]
            iwork[i] = 1
            inside = False
        else:
            x[i] = v
            iwork[i] = 0
    return inside


@kernel
def active_set(
    H: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x: FloatArray,
    work: FloatArray,
    mwork: FloatArray,
    iwork: IntArray,
) -> int:
    """The active-set iterations from the clipped point ``x`` and its bounds ``iwork[:n]`` (:func:`clip_to_box`);
    returns the number of linear solves (counting the unconstrained one), or -1.

    A kernel of its own, called only when a bound is hit (the clipping before it is inlined into the callers).
    """
    n = f.shape[0]
    A = mwork[0]  # free block of H
    Lf = mwork[1]  # its factor
    rhs = work[0]
    y = work[1]
    g = work[2]
    state = iwork[0:n]  # 0 free, -1 at lower bound, +1 at upper bound
    free = iwork[n : 2 * n]
    solves = 1
    for _ in range(10 * n + 10):
        nf = 0 * n  # not the literal 0: numba would also compile the factorization for a constant nf
        for i in range(n):
            if state[i] == 0:
                free[nf] = i
                nf += 1
        if nf > 0:
            for a in range(nf):
                i = free[a]
                t = -f[i]
                for j in range(n):
                    if state[j] != 0:
                        t -= H[i, j] * x[j]
                rhs[a] = t
                for b in range(nf):
                    A[a, b] = H[i, free[b]]
            if not factor_and_forward(A, nf, Lf, rhs, rhs, 1.0, False, y, y):
                return -1
            back_substitute(Lf, nf, False, y, y)
            solves += 1
            # largest step alpha in (0, 1] from x_F towards y that stays in the box
            alpha = 1.0
            block = -1
            for a in range(nf):
                i = free[a]
                d = y[a] - x[i]
                if d < 0.0 and y[a] < lb[i]:
                    r = (lb[i] - x[i]) / d
                    if r < alpha:
                        alpha = r
                        block = a
                elif d > 0.0 and y[a] > ub[i]:
                    r = (ub[i] - x[i]) / d
                    if r < alpha:
                        alpha = r
                        block = a
            if block >= 0:
                for a in range(nf):
                    i = free[a]
                    x[i] = x[i] + alpha * (y[a] - x[i])
                i = free[block]
                if y[block] < lb[i]:
                    x[i] = lb[i]
                    state[i] = -1
                else:
                    x[i] = ub[i]
                    state[i] = 1
                continue
            for a in range(nf):
                x[free[a]] = y[a]
        # x minimizes over the current face: check the multipliers of the fixed variables
        worst = worst_multiplier(H, f, x, state, g)
        if worst < 0:
            return solves
        state[worst] = 0
    return -1


@kernel
def solve_box_qp(
    H: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x: FloatArray,
    work: FloatArray,
    mwork: FloatArray,
    iwork: IntArray,
) -> int:
    """Solve the box QP into ``x`` (n,): factor ``H`` (into ``mwork``), then :func:`solve_box_qp_factored`.

    Args:
        H: (n, n) SPD. f, lb, ub: (n,), ``lb <= ub``.
        x: (n,) output.
        work: (3, n) and mwork: (2, n, n) float scratch. iwork: (2n,) int scratch.

    Returns:
        The number of linear solves (>= 1), or -1 (see :func:`solve_box_qp_factored`).
    """
    n = f.shape[0]
    L = mwork[1]  # the factor is read once, before the active-set loop reuses this scratch
    return solve_box_qp_factored(H, L, cholesky(H, n, L), f, lb, ub, x, work, mwork, iwork)


def box_qp(H: FloatArray, f: FloatArray, lb: FloatArray, ub: FloatArray) -> tuple[FloatArray, int]:
    """Convenience wrapper: allocate the workspaces and solve. Returns ``(x, solves)``."""
    Hm = np.ascontiguousarray(H, dtype=np.float64)
    n = Hm.shape[0]
    x = np.empty(n)
    status = solve_box_qp(
        Hm,
        np.ascontiguousarray(f, dtype=np.float64),
        np.ascontiguousarray(lb, dtype=np.float64),
        np.ascontiguousarray(ub, dtype=np.float64),
        x,
        np.empty((3, n)),
        np.empty((2, n, n)),
        np.empty(2 * n, dtype=np.int64),
    )
    return x, int(status)


__all__ = [
    "QP_ROWS",
    "active_set",
    "back_substitute",
    "box_qp",
    "cholesky",
    "cholesky_column",
    "cholesky_solve",
    "clip_to_box",
    "face_step",
    "factor_and_forward",
    "solve_box_qp",
    "solve_box_qp_factored",
    "solve_box_qp_from",
    "solve_box_qps",
    "worst_multiplier",
]
