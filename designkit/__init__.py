"""designkit: slit widths for slit-check dams from the DEM database.

>>> from designkit import recommend_slit
>>> rec = recommend_slit(0.5, theta=20, phi=30)       # boulders of r* = 0.5 m and larger
>>> rec.s_min, rec.s_max, rec.mechanism, rec.warnings

Modules: :mod:`designkit.models` (scikit-learn estimators of the mechanism, E_m and E_K over θ/φ, S/r, φ),
:mod:`designkit.selection` (cross-validation by slope, calibration), :mod:`designkit.region` (the sampled
region), :mod:`designkit.surrogate` (the models fitted to a release), :mod:`designkit.stores` (the shipped store, which
designkit only reads, and the user stores its fresh runs go to), :mod:`designkit.recommend` (``recommend_slit``),
:mod:`designkit.plots` (design charts). Command line: ``python -m designkit --help``.
"""

from .models import FEATURES, MECHANISMS, EfficiencyRegressor, MechanismClassifier
from .recommend import (OBJECTIVES, Band, FreshRunsInterrupted, OutsideSampledRegion, Recommendation, recommend_slit,
                        select_band)
from .region import SampledRegion
from .surrogate import Surrogate, load_surrogate

__all__ = ["recommend_slit", "Recommendation", "OutsideSampledRegion", "FreshRunsInterrupted", "select_band", "Band",
           "OBJECTIVES", "Surrogate", "load_surrogate", "SampledRegion", "MechanismClassifier", "EfficiencyRegressor",
           "FEATURES", "MECHANISMS"]
