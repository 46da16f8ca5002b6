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

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

__all__ = ['FohDiscretisation', 'FohSystem', 'discretise_foh']

FloatArray = NDArray[np.float64]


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
    expo = scipy.linalg.expm(block * short)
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
    expo = scipy.linalg.expm(block * step_s)
    forms = [_quadratic_form_integral(a_aug, m, step_s) for m in (weights or [])]
    stacked = np.array(forms) if forms else np.zeros((0, n, n))
    return FohDiscretisation(
        step_s=step_s,
        transition=np.ascontiguousarray(expo[:n, :n]),
        integral=np.ascontiguousarray(expo[:n, n:]),
        quadratic_forms=np.ascontiguousarray(stacked),
    )
