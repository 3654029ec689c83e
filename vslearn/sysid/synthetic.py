"""Known linear systems for tests, benchmarks and docs: the ground truth CVA should recover.

Simulation runs mode by mode with ``scipy.signal.lfilter`` (C speed), so a million samples
take well under a second and tests stay fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class LinearSystem:
    """x(t+1) = A x(t) + B u(t) + w(t),  y(t) = C x(t) + D u(t) + v(t)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def order(self) -> int:
        return self.A.shape[0]

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def random_system(
    n: int, m: int, q: int, seed: int, eigenvalues=None, feedthrough: bool = False
) -> LinearSystem:
    """A random stable system with the given eigenvalues (real, or conjugate pairs)."""
    rng = np.random.default_rng(seed)
    if eigenvalues is None:
        eigenvalues = rng.uniform(0.2, 0.9, size=n) * rng.choice([-1, 1], size=n)
    eig = np.asarray(eigenvalues, dtype=complex)
    if eig.size != n:
        raise ValueError("need n eigenvalues")
    J = np.zeros((n, n))
    i = 0
    while i < n:
        lam = eig[i]
        if abs(lam.imag) > 1e-12:
            J[i : i + 2, i : i + 2] = [[lam.real, lam.imag], [-lam.imag, lam.real]]
            i += 2
        else:
            J[i, i] = lam.real
            i += 1
    T = rng.normal(size=(n, n)) + 2.0 * np.eye(n)
    A = T @ J @ np.linalg.inv(T)
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(q, n))
    D = rng.normal(size=(q, m)) if feedthrough else np.zeros((q, m))
    return LinearSystem(A, B, C, D)


def simulate_system(
    system: LinearSystem,
    n_samples: int,
    seed: int,
    state_noise: float = 0.0,
    output_noise: float = 0.0,
    inputs: str = "ternary",
    u=None,
):
    """Simulate from x(0) = 0; returns (u, y). Inputs: 'ternary' {-1,0,1} (like robot
    actions), 'gaussian', or an explicit array ``u``."""
    rng = np.random.default_rng(seed)
    n, m = system.B.shape
    if u is None:
        if inputs == "ternary":
            u = rng.integers(-1, 2, size=(n_samples, m)).astype(float)
        else:
            u = rng.normal(size=(n_samples, m))
    u = np.asarray(u, dtype=float).reshape(n_samples, m)
    drive = u @ system.B.T + state_noise * rng.normal(size=(n_samples, n))
    lam, V = np.linalg.eig(system.A)
    modal = drive @ np.linalg.inv(V).T  # e'(t) = V^-1 e(t)
    z = np.empty((n_samples, n), dtype=complex)
    for i in range(n):
        z[:, i] = lfilter([1.0], [1.0, -lam[i]], modal[:, i])
    x = np.zeros((n_samples, n))
    x[1:] = (z[:-1] @ V.T).real  # x(t) = sum_{j>=1} A^(j-1) e(t-j)
    y = (
        x @ system.C.T
        + u @ system.D.T
        + output_noise * rng.normal(size=(n_samples, system.C.shape[0]))
    )
    return u, y
