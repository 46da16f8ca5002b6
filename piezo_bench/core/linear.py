"""Exact first-order-hold discretisation of linear systems, with exact energy integrals.

A linear system ``s' = A s + B u + B_d u'`` whose inputs ``u`` are piecewise linear in time
(first-order hold between samples) is itself linear in the augmented state
``z = [s, u, du]`` with ``du`` the constant slope over a step::

    z' = [[A, B, B_d], [0, 0, I], [0, 0, 0]] z

so one step is ``z(h) = expm(A_aug h) z(0)``, exact even where ``A`` is stiff (the PE stack's
20 kHz mode against a 1 ms step). Power flows are quadratic forms ``z^T M z`` of the
augmented state; their integrals over a step are ``z(0)^T W z(0)`` with
``W = int_0^h expm(A_aug^T t) M expm(A_aug t) dt``, computed by Van Loan's block exponential
on a short interval and then doubled, so no ``expm(+A h)`` of a stiff matrix overflows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['FohDiscretisation', 'FohSystem', 'discretise_foh', 'expm', 'expm_of_multiples']

FloatArray = NDArray[np.float64]

#: Coefficients of the [13/13] Pade approximant of exp (Higham 2005, SIAM J. Matrix Anal.
#: Appl. 26(4), 1179-1193, eq. 10.33 of his 2008 book) and its scaling threshold theta_13.
_PADE_13 = (
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
)
_THETA_13 = 5.371920351148152


def expm(a: FloatArray) -> FloatArray:
    """Matrix exponential: balancing, then scaling and squaring with the [13/13] Pade approximant.

    The bench's matrices are badly scaled (states in m, m/s and V; ``k / m ~ 1.6e10`` beside
    entries of 1). A diagonal similarity by powers of two (exact) first equalises each
    state's row and column norms (Parlett and Reinsch 1969); the scaling then uses the norms
    ``||A^k||^(1/k)``, k = 6, 8, 10, in place of ``||A||`` (Al-Mohy and Higham 2009, SIAM J.
    Matrix Anal. Appl. 31(3), 970-989). This is the module's own so that the nodes need not
    import scipy.linalg (~0.5 s of start-up each); a test holds it to scipy's and to a
    60-digit reference.
    """
    a = np.asarray(a, dtype=np.float64)
    n = a.shape[0]
    if a.shape != (n, n):
        msg = f'expm needs a square matrix, got shape {a.shape}'
        raise ValueError(msg)
    if n == 0 or not np.any(a):
        return np.eye(n)
    balanced, d = _balance(a)
    return np.asarray(d[:, None] * _pade_13_expm(balanced) / d[None, :], dtype=np.float64)


def expm_of_multiples(a: FloatArray, scales: list[float]) -> list[FloatArray]:
    """``[expm(a * s) for s in scales]``, balancing ``a`` once: the same bits, in a third of the time.

    Balancing decides on ratios of row and column norms, which scaling does not change, and
    its similarity is by powers of two, exact: so ``a * s`` balances with the same ``D``, and
    ``D^-1 (a s) D`` is ``(D^-1 a D) s`` to the bit. (A test holds the two to each other.)
    """
    a = np.asarray(a, dtype=np.float64)
    n = a.shape[0]
    if n == 0 or not np.any(a):
        return [np.eye(n) for _ in scales]
    balanced, d = _balance(a)
    return [np.asarray(d[:, None] * _pade_13_expm(balanced * s) / d[None, :], dtype=np.float64) for s in scales]


def _balance(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(D^-1 A D, diag D)`` with ``D`` powers of two equalising off-diagonal row and column norms.

    The norms are summed once and then kept up to date as states are scaled (by powers of
    two, so the scaled entries are exact): an index's sums in Python floats, the others by
    one vector update per scaling, instead of two array sums for every index of every sweep.
    """
    a = a.copy()
    n = a.shape[0]
    d = np.ones(n)
    magnitude = np.abs(a)
    np.fill_diagonal(magnitude, 0.0)
    columns = magnitude.sum(axis=0)
    rows = magnitude.sum(axis=1)
    for _ in range(64):
        changed = False
        for i in range(n):
            column, row = float(columns[i]), float(rows[i])
            if column == 0.0 or row == 0.0:
                continue
            f = 2.0 ** round(0.5 * math.log2(row / column))
            if column * f + row / f < 0.95 * (column + row):
                a[:, i] *= f
                a[i, :] /= f
                d[i] *= f
                rows += magnitude[:, i] * (f - 1.0)  # every row's entry in column i, times f
                columns += magnitude[i, :] * (1.0 / f - 1.0)  # every column's entry in row i, over f
                magnitude[:, i] *= f
                magnitude[i, :] /= f
                columns[i] = column * f
                rows[i] = row / f
                changed = True
        if not changed:
            break
    return a, d


def _pade_13_expm(a: FloatArray) -> FloatArray:
    ident = np.eye(a.shape[0])
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a2 @ a4
    a8 = a4 @ a4

    def root_norm(power: FloatArray, k: int) -> float:
        return float(float(np.linalg.norm(power, 1)) ** (1.0 / k))

    d8 = root_norm(a8, 8)
    eta = min(max(root_norm(a6, 6), d8), max(d8, root_norm(a8 @ a2, 10)))  # their eta_5
    squarings = max(0, math.ceil(math.log2(eta / _THETA_13))) if eta > 0.0 else 0
    scale = 2.0**-squarings
    a, a2, a4, a6 = a * scale, a2 * scale**2, a4 * scale**4, a6 * scale**6
    b = _PADE_13
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * ident)
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * ident
    result = np.linalg.solve(v - u, v + u)
    for _ in range(squarings):
        result = result @ result
    return np.asarray(result, dtype=np.float64)


@dataclass(frozen=True)
class FohSystem:
    """Continuous system ``s' = A s + B u + B_d u'`` with first-order-hold inputs ``u``."""

    a: FloatArray
    b: FloatArray
    b_rate: FloatArray

    @property
    def n_states(self) -> int:
        return int(self.a.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.b.shape[1])

    @property
    def n_augmented(self) -> int:
        return self.n_states + 2 * self.n_inputs

    def augmented(self) -> FloatArray:
        """``A_aug`` of the augmented state ``[s, u, du]``."""
        ns, nu = self.n_states, self.n_inputs
        a_aug = np.zeros((ns + 2 * nu, ns + 2 * nu))
        a_aug[:ns, :ns] = self.a
        a_aug[:ns, ns : ns + nu] = self.b
        a_aug[:ns, ns + nu :] = self.b_rate
        a_aug[ns : ns + nu, ns + nu :] = np.eye(nu)
        return a_aug


@dataclass(frozen=True)
class FohDiscretisation:
    """One step of length ``step_s`` of an `FohSystem`.

    ``transition`` maps ``z(0)`` to ``z(h)``; ``integral`` maps it to ``int_0^h z dt``;
    ``quadratic_forms[m]`` is ``W_m`` with ``int_0^h z^T M_m z dt = z(0)^T W_m z(0)``.
    """

    step_s: float
    transition: FloatArray
    integral: FloatArray
    quadratic_forms: FloatArray


def _doubling_count(a_aug: FloatArray, step_s: float) -> int:
    """How many halvings bring ``|lambda| h`` of ``A_aug`` below 0.5 (Van Loan stays well scaled)."""
    spectral_radius = float(np.max(np.abs(np.linalg.eigvals(a_aug)))) if a_aug.size else 0.0
    scaled = spectral_radius * step_s
    return 0 if scaled <= 0.5 else int(np.ceil(np.log2(scaled / 0.5)))


def _quadratic_form_integral(a_aug: FloatArray, weight: FloatArray, step_s: float) -> FloatArray:
    """``int_0^h expm(A^T t) M expm(A t) dt`` by Van Loan on ``h / 2^K`` then K doublings."""
    n = a_aug.shape[0]
    halvings = _doubling_count(a_aug, step_s)
    short = step_s / 2**halvings
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a_aug.T
    block[:n, n:] = weight
    block[n:, n:] = a_aug
    expo = expm(block * short)
    phi = expo[n:, n:]
    gram = phi.T @ expo[:n, n:]
    for _ in range(halvings):
        # W(2h) = W(h) + Phi(h)^T W(h) Phi(h)
        gram = gram + phi.T @ gram @ phi
        phi = phi @ phi
    return np.asarray(0.5 * (gram + gram.T), dtype=np.float64)


def discretise_foh(system: FohSystem, step_s: float, weights: list[FloatArray] | None = None) -> FohDiscretisation:
    """Exact FOH discretisation of ``system`` over ``step_s``, with the energy forms ``weights``.

    Parameters
    ----------
    system : FohSystem
        The continuous linear system.
    step_s : float
        Step length [s].
    weights : list of (n_aug, n_aug) arrays, optional
        Symmetric matrices ``M`` of power flows ``z^T M z`` [W] to be integrated exactly.
    """
    a_aug = system.augmented()
    n = a_aug.shape[0]
    # expm([[A, I], [0, 0]] h) = [[Phi, int_0^h Phi dt], [0, I]]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = a_aug
    block[:n, n:] = np.eye(n)
    expo = expm(block * step_s)
    # (a flow that is zero here integrates to zero: no Van Loan for it)
    forms = [_quadratic_form_integral(a_aug, m, step_s) if np.any(m) else np.zeros((n, n)) for m in (weights or [])]
    stacked = np.array(forms) if forms else np.zeros((0, n, n))
    return FohDiscretisation(
        step_s=step_s,
        transition=np.ascontiguousarray(expo[:n, :n]),
        integral=np.ascontiguousarray(expo[:n, n:]),
        quadratic_forms=np.ascontiguousarray(stacked),
    )
