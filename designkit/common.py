"""What the estimators of :mod:`designkit.models` and their fitted form (:mod:`designkit.fitted`) share, without
scikit-learn: the design coordinates, the mechanism labels, the links of the efficiency regressors and the
one-BLAS-thread context.

Kept apart from :mod:`designkit.models`, which imports scikit-learn (about 1.5 s of a cold start on two cores),
so that the modules that need only these names do not import it. :mod:`designkit.models` re-exports every name
here; its module docstring describes the links.
"""

from __future__ import annotations

import numpy as np

from dem.measurements import MECHANISMS  # R, P, B, I (Fig. 15): the labels the engine gives the runs

__all__ = ["FEATURES", "MECHANISMS", "Z90", "LINKS", "FRACTION_CLIP", "link_forward", "link_inverse",
           "one_blas_thread"]

FEATURES = ("theta_over_phi", "s_over_r", "phi")
Z90 = 1.6448536269514722  # a 90 % interval is mean ± Z90 σ (normal quantile 0.95)
LINKS = ("identity", "logit")
# a fraction is clipped to [ε, 1 − ε] before its logit: logit(0.98) = 3.9, so a run that kept everything does not
# pull the latent curve far out, and the noise of a value near 0 or 1 does not dominate the fit (on the synthetic
# linear truth of the tests ε = 0.005 doubled the leave-one-slope-out RMSE); predictions stay within (0, 1), and
# near [0.02, 0.98] at the data: a retention of 0.98 or more reads as 0.98
FRACTION_CLIP = 0.02


def link_forward(y, link: str) -> np.ndarray:
    """y in the space the regressor fits: y itself ("identity") or logit(clip(y, ε, 1 − ε)) ("logit")."""
    y = np.asarray(y, dtype=float)
    if link == "identity":
        return y
    if link == "logit":
        c = np.clip(y, FRACTION_CLIP, 1.0 - FRACTION_CLIP)
        return np.log(c) - np.log1p(-c)
    raise ValueError(f"link must be one of {LINKS}, got {link!r}")


def link_inverse(z, link: str) -> np.ndarray:
    """The inverse of :func:`link_forward` (the logistic function for "logit"), without the clipping."""
    z = np.asarray(z, dtype=float)
    if link == "identity":
        return z
    if link == "logit":
        return 0.5 * (1.0 + np.tanh(0.5 * z))  # expit, without overflow warnings
    raise ValueError(f"link must be one of {LINKS}, got {link!r}")


_CONTROLLER = None


def blas_controller():
    """The process's threadpoolctl controller of the BLAS thread pools (numpy's and scipy's OpenBLAS or MKL),
    found once per process (finding them costs milliseconds, more than a prediction)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def one_blas_thread():
    """Context in which BLAS (numpy's and scipy's OpenBLAS or MKL) runs on one thread."""
    return blas_controller().limit(limits=1, user_api="blas")
