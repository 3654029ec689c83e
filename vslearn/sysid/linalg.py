"""Small, never-failing linear algebra for CVA: rank-revealing inverse square roots and solves.

CVA needs Sigma^-1/2 of covariance matrices that are singular whenever a channel is
constant, duplicated or a linear combination of others. These helpers work in the
eigenbasis and ignore directions whose eigenvalue is below ``rtol`` times the largest, so
they return a pseudo-inverse instead of raising LinAlgError.
"""

from __future__ import annotations

import contextlib

import numpy as np

#: eigenvalues below RTOL * largest are treated as zero (the data are scaled to unit variance).
RTOL = 1e-10
#: floor of the eigenvalues of a residual covariance R (scaled units) when taking log|R|.
LOGDET_FLOOR = 1e-12


def sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


def inv_sqrt_psd(s: np.ndarray, rtol: float = RTOL) -> tuple[np.ndarray, int]:
    """Pseudo-inverse square root of a symmetric PSD matrix and its numerical rank."""
    if s.size == 0:
        return np.zeros_like(s), 0
    w, v = np.linalg.eigh(sym(s))
    top = max(float(w[-1]), 0.0)
    keep = w > rtol * top if top > 0 else np.zeros_like(w, dtype=bool)
    inv = np.zeros_like(w)
    inv[keep] = 1.0 / np.sqrt(w[keep])
    return (v * inv) @ v.T, int(keep.sum())


def pinv_psd(s: np.ndarray, rtol: float = RTOL) -> np.ndarray:
    """Pseudo-inverse of a symmetric PSD matrix (eigenvalues below rtol * largest dropped)."""
    if s.size == 0:
        return np.zeros_like(s)
    w, v = np.linalg.eigh(sym(s))
    top = max(float(w[-1]), 0.0)
    keep = w > rtol * top if top > 0 else np.zeros_like(w, dtype=bool)
    inv = np.zeros_like(w)
    inv[keep] = 1.0 / w[keep]
    return (v * inv) @ v.T


def logdet_psd(r: np.ndarray, floor: float = LOGDET_FLOOR) -> float:
    """log|R| with eigenvalues floored at ``floor`` (a perfectly predicted channel stays finite)."""
    if r.size == 0:
        return 0.0
    w = np.linalg.eigvalsh(sym(r))
    return float(np.sum(np.log(np.maximum(w, floor))))


def single_threaded_blas():
    """Limit BLAS to one thread while fitting (a context manager).

    CVA's matrices are small (covariances of a few hundred rows) or thin (w x N lagged
    products), where OpenBLAS threads only add synchronisation: on a loaded 2-core machine
    a 100k-sample search ran 2-9x faster single-threaded. Uses threadpoolctl when
    installed, else does nothing.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")
