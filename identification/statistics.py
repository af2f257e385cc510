"""The statistics of a least-squares fit, shared by every fit in the project.

The covariance of the estimates from the Gauss-Newton information J^T J (with directions the
data do not constrain mapped to infinite variance), the correlation matrix, and the
identifiability verdict of each value (relative standard error and correlation thresholds):
used by ``identification.fit`` (logs), ``identification.features`` and
``auvjax.studies.calibration`` (scalar features of runs), and ``identification.steady`` (bench
sheets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ParameterEstimate", "correlation", "covariance", "judge", "pct"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted value (a path, or a tied group of paths).

    Attributes:
        name: path or tie pattern; paths: the scalar paths it sets.
        value, initial: fitted and starting physical values.
        std_error: standard error in physical units (inf if the data do not constrain it).
        relative_std_error: std_error / |value|.
        identifiable: False when the data cannot pin it down (see ``reasons``).
        reasons: why not (relative error above threshold, correlated partners).
        transform: the reparameterisation used.
    """

    name: str
    paths: tuple
    value: float
    initial: float
    std_error: float
    relative_std_error: float
    identifiable: bool
    reasons: tuple
    transform: str


def pct(x: float) -> str:
    """A fraction as a percentage with 3 significant digits ("inf" if infinite)."""
    return f"{100 * x:.3g}%" if math.isfinite(x) else "inf"


def correlation(cov: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance; undefined entries (infinite variance) are NaN."""
    sd = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return corr


def judge(prm, value, se, corr, i, names, rse_threshold, corr_threshold, reasons=()):
    """The :class:`ParameterEstimate` of parameter ``prm`` (row ``i`` of ``corr``, whose
    columns are ``names``), not identifiable for any of ``reasons``, a relative standard error
    above ``rse_threshold`` or a correlation beyond ``corr_threshold`` with another."""
    rse = se / abs(value) if value != 0 else math.inf
    reasons = list(reasons)
    if not rse <= rse_threshold:
        reasons.append(f"relative std error {pct(rse)} > {pct(rse_threshold)}")
    partners = [(names[j], corr[i, j]) for j in range(len(names))
                if j != i and np.isfinite(corr[i, j]) and abs(corr[i, j]) > corr_threshold]
    if partners:
        reasons.append("correlated with " + ", ".join(f"{n} ({c:+.3f})" for n, c in partners))
    return ParameterEstimate(
        name=prm.name, paths=prm.paths, value=float(value), initial=prm.initial,
        std_error=float(se), relative_std_error=float(rse), identifiable=not reasons,
        reasons=tuple(reasons), transform=prm.transform,
    )


def covariance(A: np.ndarray) -> np.ndarray:
    """(J^T J)^-1 with unconstrained directions mapped to infinite variance.

    Scaled to unit diagonal first (the correlation form, whose conditioning is what matters),
    then inverted by eigen-decomposition; eigenvalues below 1e-13 of the largest count as 0,
    and variance along them as infinite for every parameter with a share of 1% or more there.
    """
    n = A.shape[0]
    d = np.sqrt(np.maximum(np.diag(A), 0.0))
    ok = d > 0
    cov = np.full((n, n), np.nan)
    if not ok.any():
        np.fill_diagonal(cov, np.inf)
        return cov
    Ao = A[np.ix_(ok, ok)] / np.outer(d[ok], d[ok])
    lam, V = np.linalg.eigh(Ao)
    good = lam > 1e-13 * lam.max()
    Ci = (V[:, good] / lam[good]) @ V[:, good].T
    C = Ci / np.outer(d[ok], d[ok])
    bad_dirs = V[:, ~good]
    # A parameter with a real share (1% of its length or more) in an unconstrained direction
    # has infinite variance; eigenvector leakage of rounding size does not make it so.
    inf_par = (np.sum(bad_dirs**2, axis=1) > 1e-4 if bad_dirs.size
               else np.zeros(ok.sum(), bool))
    C = C.copy()
    C[inf_par, :] = np.nan
    C[:, inf_par] = np.nan
    C[inf_par, inf_par] = np.inf
    idx = np.flatnonzero(ok)
    cov[np.ix_(idx, idx)] = C
    for i in np.flatnonzero(~ok):
        cov[i, i] = np.inf
    return cov
