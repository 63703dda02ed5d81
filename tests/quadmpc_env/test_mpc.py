"""The condensed MPC problem and the exact box-QP solver against independent references."""

from __future__ import annotations

import math

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from scipy.optimize import lsq_linear

from quadmpc_env.boxqp import (
    QP_ROWS,
    back_substitute,
    box_qp,
    cholesky,
    cholesky_solve,
    factor_and_forward,
    solve_box_qp_factored,
    solve_box_qps,
)
from quadmpc_env.mpc import attitude_references, prediction_matrices, qp_terms


def dense_problem(Np: int, Nc: int, dt: float, Q: np.ndarray, G: np.ndarray, beta: float, e0: np.ndarray):  # type: ignore[no-untyped-def]
    """Predictions of e(k+1) = A e + beta [0,1]' u by explicit rollout (independent of the kernel)."""
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([0.0, beta])
    Phi = np.zeros((2 * Np, 2))
    Gam = np.zeros((2 * Np, Nc))
    for col in range(Nc):
        e = np.zeros(2)
        for j in range(Np):
            u = 1.0 if min(j, Nc - 1) == col else 0.0
            e = A @ e + B * u
            Gam[2 * j : 2 * j + 2, col] = e
    for j in range(Np):
        Phi[2 * j : 2 * j + 2] = np.linalg.matrix_power(A, j + 1)
    W = np.zeros((2 * Np, 2 * Np))
    for j in range(Np):
        W[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = G if j == Np - 1 else Q
    return Phi, Gam, W


@pytest.mark.parametrize(("Np", "Nc"), [(5, 1), (10, 3), (20, 5), (40, 10), (7, 7)])
def test_condensed_qp_matches_rollout(Np: int, Nc: int, rng: np.random.Generator) -> None:
    dt = 0.01
    q1, q2, g1, g2, r = 50.0, 3.0, 80.0, 7.0, 0.3
    beta = 0.0123
    e0 = rng.normal(0, 1, 2)
    Phi, Gam, W = dense_problem(Np, Nc, dt, np.diag([q1, q2]), np.diag([g1, g2]), beta, e0)
    M = np.zeros((Nc, Nc))
    F = np.zeros((Nc, 2))
    prediction_matrices(Np, Nc, dt, q1, q2, g1, g2, M, F, np.zeros((2, Nc)))
    H = np.zeros((Nc, Nc))
    f = np.zeros(Nc)
    qp_terms(M, F, r, beta, e0[0], e0[1], H, f)
    H_ref = 2 * (Gam.T @ W @ Gam + r * np.eye(Nc))
    f_ref = 2 * Gam.T @ W @ Phi @ e0
    assert np.allclose(H, H_ref, rtol=1e-12, atol=1e-15)
    assert np.allclose(f, f_ref, rtol=1e-12, atol=1e-15)
    # unconstrained: closed form of the least-squares problem
    Asq = np.vstack([np.sqrt(W) @ Gam, np.sqrt(r) * np.eye(Nc)])
    bsq = np.concatenate([-np.sqrt(W) @ Phi @ e0, np.zeros(Nc)])
    u_ls = np.linalg.lstsq(Asq, bsq, rcond=None)[0]
    x, status = box_qp(H, f, -np.inf * np.ones(Nc), np.inf * np.ones(Nc))
    assert status == 1
    assert np.allclose(x, u_ls, rtol=1e-8, atol=1e-10)
    # active bounds: bounded-variable least squares (an exact active-set method) as the reference
    lim = 0.3 * np.abs(u_ls).max()
    lb, ub = -lim * np.ones(Nc), lim * np.ones(Nc)
    x_b, status_b = box_qp(H, f, lb, ub)
    ref = lsq_linear(Asq, bsq, bounds=(lb, ub), method="bvls", tol=1e-14).x
    assert status_b >= 1
    assert np.any(np.isclose(np.abs(x_b), lim))
    assert np.allclose(x_b, ref, atol=1e-9 * max(1.0, lim))


def osqp_box(H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    n = len(f)
    prob = osqp.OSQP()
    prob.setup(
        sp.triu(sp.csc_matrix(H), format="csc"), f, sp.eye(n, format="csc"), lb, ub,
        verbose=False, eps_abs=1e-12, eps_rel=1e-12, polishing=True, max_iter=400000,
    )  # fmt: skip
    return np.asarray(prob.solve(raise_error=False).x)


def test_box_qp_agrees_with_osqp_on_thousands_of_random_problems(
    rng: np.random.Generator, capfd: pytest.CaptureFixture[str]
) -> None:
    worst = 0.0
    n_active = 0
    for trial in range(3000):
        n = int(rng.integers(1, 11))
        # MPC-like conditioning: H = 2 (beta^2 M + r I) with M PSD of widely varying scale
        L = rng.normal(size=(n, n)) * 10 ** rng.uniform(-2, 2)
        H = 2 * (L @ L.T + 10 ** rng.uniform(-3, 1) * np.eye(n))
        f = rng.normal(size=n) * 10 ** rng.uniform(-1, 2)
        lb = -(10 ** rng.uniform(-2, 1, n))
        ub = 10 ** rng.uniform(-2, 1, n)
        if trial % 3 == 0:  # one-sided shifted boxes, like U1 in [0, U1B] around U1_ref
            lb = lb + ub * 0.5
        x, status = box_qp(H, f, lb, ub)
        assert status >= 1
        assert np.all(x >= lb) and np.all(x <= ub)
        # KKT to rounding: gradient sign conditions at the bounds, zero in the interior
        g = H @ x + f
        scale = np.abs(H).max() * np.abs(x).max() + np.abs(f).max()
        free = (x > lb) & (x < ub)
        assert np.all(np.abs(g[free]) <= 1e-9 * scale)
        assert np.all(g[x == lb] >= -1e-9 * scale) and np.all(g[x == ub] <= 1e-9 * scale)
        ref = osqp_box(H, f, lb, ub)
        worst = max(worst, float(np.abs(x - ref).max() / max(1.0, np.abs(ref).max())))
        n_active += int((~free).any())
    capfd.readouterr()  # OSQP's C code prints polishing notes
    assert worst < 1e-6
    assert n_active > 1000  # the test exercised active bounds, not only interior solutions


def test_the_pair_solver_is_a_factorization_and_two_single_solves_bit_for_bit(rng: np.random.Generator) -> None:
    """solve_box_qps (the factorization with both unconstrained minimizers' forward solves folded in, the first
    active-set iteration inline for the usual faces) gives exactly the factor ``cholesky`` gives and what
    solve_box_qp_factored gives each QP with it, on MPC-like pairs whose bounds are hit, and on each QP of the pair
    alone (the altitude QP's call); a Hessian that is not positive definite gets -1 and the box point nearest 0."""
    f_, lb_, ub_, x_ = (QP_ROWS.index(r) for r in ("f", "lb", "ub", "solution"))
    faces = 0
    for trial in range(3000):
        n = int(rng.integers(1, 11))
        M = rng.normal(size=(n, n)) * 10 ** rng.uniform(-2, 2)
        H = 2 * (M @ M.T + 10 ** rng.uniform(-3, 1) * np.eye(n))
        if trial % 100 == 99:  # indefinite: one negative eigenvalue
            H -= 2.0 * np.linalg.eigvalsh(H).min() * np.eye(n) + np.diag(np.r_[np.zeros(n - 1), 1.0])
        L = np.zeros((n, n))
        ok = bool(cholesky(H, n, L))
        assert ok == (trial % 100 != 99)
        umax = 10 ** rng.uniform(-2, 0)
        q = np.zeros((2, len(QP_ROWS), n))
        for j in range(2):  # one box for all moves, shifted by a reference input (as planar_problem sets them)
            shift = rng.uniform(-umax, umax)
            q[j, lb_], q[j, ub_] = -umax - shift, umax - shift
            q[j, f_] = rng.normal(size=n) * 10 ** rng.uniform(-1, 2)
        work, mwork, iwork = np.zeros((3, n)), np.zeros((2, n, n)), np.zeros(2 * n, dtype=np.int64)
        single = q.copy()
        Lq = np.zeros((n, n))
        s1, s2 = solve_box_qps(H, Lq, q, work, mwork, iwork)
        if ok:
            assert np.array_equal(np.tril(Lq).view(np.int64), np.tril(L).view(np.int64)), trial
        for j, sj in enumerate((s1, s2)):
            x = np.zeros(n)
            ref = solve_box_qp_factored(H, L, ok, q[j, f_], q[j, lb_], q[j, ub_], x, work, mwork, iwork)
            assert sj == ref and np.array_equal(q[j, x_].view(np.int64), x.view(np.int64)), trial
            alone = solve_box_qps(H, np.zeros((n, n)), single[j : j + 1], work, mwork, iwork)
            assert alone == (ref, ref) and np.array_equal(single[j, x_].view(np.int64), x.view(np.int64)), trial
            faces += sj == 2 and int(((x == q[j, lb_]) | (x == q[j, ub_])).sum()) == n - 1
    assert faces > 200  # the inline first iteration ended the method on one free variable (348 of 6000 here)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_fused_factorization_and_solves_are_cholesky_then_cholesky_solve_bit_for_bit(
    sign: float, rng: np.random.Generator
) -> None:
    """factor_and_forward then back_substitute (what solve_box_qps and the active-set iterations run) against
    cholesky then cholesky_solve, for one right-hand side and for two, on the leading block of a larger buffer (the
    active-set iterations factor a free block of nf < n variables): the same factor and solutions to the last bit."""
    for trial in range(500):
        n = int(rng.integers(1, 11))
        nb = n + int(rng.integers(0, 3))  # buffers larger than the block, as the active set's are
        M = rng.normal(size=(n, n)) * 10 ** rng.uniform(-2, 2)
        A = np.zeros((nb, nb))
        A[:n, :n] = M @ M.T + 10 ** rng.uniform(-4, 1) * np.eye(n)
        b1, b2 = rng.normal(size=(2, nb)) * 10 ** rng.uniform(-2, 2)
        L = np.zeros((nb, nb))
        assert cholesky(A, n, L)
        want1, want2 = np.zeros(nb), np.zeros(nb)
        cholesky_solve(L, b1, sign, n, want1)
        cholesky_solve(L, b2, sign, n, want2)
        for pair in (True, False):
            Lf, y1, y2 = np.zeros((nb, nb)), np.zeros(nb), np.zeros(nb)
            assert factor_and_forward(A, n, Lf, b1, b2, sign, pair, y1, y2)
            back_substitute(Lf, n, pair, y1, y2)
            assert np.array_equal(np.tril(Lf).view(np.int64), np.tril(L).view(np.int64)), trial
            assert np.array_equal(y1.view(np.int64), want1.view(np.int64)), trial
            if pair:
                assert np.array_equal(y2.view(np.int64), want2.view(np.int64)), trial
    bad = np.diag([1.0, -1.0, 1.0])
    assert not factor_and_forward(
        bad, 3, np.zeros((3, 3)), np.ones(3), np.ones(3), sign, True, np.zeros(3), np.zeros(3)
    )


def test_box_qp_degenerate_cases() -> None:
    H = np.array([[2.0]])
    assert box_qp(H, np.array([-4.0]), np.array([0.0]), np.array([1.0]))[0][0] == 1.0
    assert box_qp(H, np.array([4.0]), np.array([0.0]), np.array([1.0]))[0][0] == 0.0
    assert box_qp(H, np.array([-1.0]), np.array([0.5]), np.array([0.5]))[0][0] == 0.5  # lb == ub
    x, status = box_qp(np.array([[1.0, 0], [0, -1.0]]), np.zeros(2), -np.ones(2), np.ones(2))
    assert status == -1 and np.all(np.abs(x) <= 1)  # not positive definite: reported, feasible


def test_attitude_references_invert_eq22(rng: np.random.Generator) -> None:
    for _ in range(200):
        phi, theta, psi = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.5, 0.5)
        ux = np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi)
        uy = np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi)
        pr, tr = attitude_references(ux, uy, math.sin(psi), math.cos(psi))
        assert pr == pytest.approx(phi, abs=1e-12) and tr == pytest.approx(theta, abs=1e-12)
