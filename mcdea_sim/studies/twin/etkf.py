"""The filter's algebra: one ensemble transform Kalman filter analysis
(:func:`etkf`), its damped form for readings far outside the prediction
(:func:`robust_etkf`) and the chi-square bound of the innovations."""

from __future__ import annotations

import dataclasses

import numpy as np

#: an update whose NIS exceeds this many times its degrees of freedom (the
#: readings far outside what the ensemble predicts: a change, a bad start)
#: is damped: the laser variance scaled up so the NIS would be this, so the
#: linear update does not overshoot (the NIS reported is the undamped one)
ROBUST_NIS = 4.0


@dataclasses.dataclass
class Analysis:
    """What one ETKF analysis found."""
    ensemble: np.ndarray      # (n, N) analysis ensemble
    innovation: np.ndarray    # (p,) readings minus the mean prediction
    nis: float                # normalised innovation squared
    dof: int                  # degrees of freedom (readings)


def etkf(X: np.ndarray, Y: np.ndarray, observed: np.ndarray, noise_var: np.ndarray | float,
         inflation: float = 1.0) -> Analysis:
    """One ensemble transform Kalman filter analysis (Hunt et al. 2007).

    Parameters
    ----------
    X:
        Prior ensemble, ``(n, N)``: one column per member (any vector: state
        and parameters).
    Y:
        The members' predicted observations, ``(p, N)``.
    observed:
        The observations, ``(p,)``.
    noise_var:
        Observation noise variances (diagonal ``R``), scalar or ``(p,)``.
    inflation:
        Multiplicative inflation ``rho`` of the prior covariance.

    Returns the analysis ensemble (mean and anomalies as the Kalman filter
    updates a Gaussian with the ensemble's mean and ``rho`` times its
    covariance) and the innovation statistics with ``S = rho Yc Yc^T /
    (N - 1) + R``.
    """
    n_members = X.shape[1]
    x_mean = X.mean(axis=1)
    A = X - x_mean[:, None]
    y_mean = Y.mean(axis=1)
    B = Y - y_mean[:, None]
    d = np.asarray(observed, dtype=float) - y_mean
    r_inv = 1.0 / np.broadcast_to(np.asarray(noise_var, dtype=float), d.shape)
    C = B.T * r_inv                                   # (N, p): Yc^T R^-1
    M = (n_members - 1) / inflation * np.eye(n_members) + C @ B
    w, V = np.linalg.eigh(M)
    w = np.maximum(w, 1e-300)
    Cd = C @ d
    VtCd = V.T @ Cd
    w_mean = V @ (VtCd / w)
    transform = (V * np.sqrt((n_members - 1) / w)) @ V.T
    X_new = x_mean[:, None] + A @ (w_mean[:, None] + transform)
    nis = float(d @ (r_inv * d) - VtCd @ (VtCd / w))
    return Analysis(X_new, d, nis, int(d.shape[0]))


_CHI2_CACHE: dict[tuple[int, float], float] = {}


def chi2_bound(dof: int, alpha: float) -> float:
    """The ``1 - alpha`` quantile of chi-square with ``dof`` degrees of freedom."""
    key = (int(dof), float(alpha))
    if key not in _CHI2_CACHE:
        from scipy.special import chdtri
        _CHI2_CACHE[key] = float(chdtri(dof, alpha)) if dof > 0 else 0.0
        if len(_CHI2_CACHE) > 4096:
            _CHI2_CACHE.clear()
    return _CHI2_CACHE[key]

def robust_etkf(X: np.ndarray, Y: np.ndarray, observed: np.ndarray, noise_var: float,
                inflation: float = 1.0) -> tuple[Analysis, bool]:
    """:func:`etkf`, damped when its NIS exceeds :data:`ROBUST_NIS` times its
    degrees of freedom (far from linear-Gaussian: a smaller step, ``R``
    inflated so the NIS would be that); the NIS reported is the undamped
    one. Returns the analysis and whether it was damped."""
    result = etkf(X, Y, observed, noise_var, inflation)
    excess = result.nis / (result.dof * ROBUST_NIS)
    if excess > 1.0:   # far from linear-Gaussian: a smaller step (R inflated)
        nis = result.nis
        result = etkf(X, Y, observed, excess * noise_var, inflation)
        result.nis = nis
        return result, True
    return result, False
