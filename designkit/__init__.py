"""designkit: slit widths for slit-check dams from the DEM database.

>>> from designkit import recommend_slit
>>> rec = recommend_slit(0.5, theta=20, phi=30)       # boulders of r* = 0.5 m and larger
>>> rec.s_min, rec.s_max, rec.mechanism, rec.warnings

Modules: :mod:`designkit.models` (scikit-learn estimators of the mechanism, E_m and E_K over θ/φ, S/r, φ),
:mod:`designkit.selection` (cross-validation by slope, calibration), :mod:`designkit.region` (the sampled
region), :mod:`designkit.surrogate` (the models fitted to a release), :mod:`designkit.stores` (the shipped store, which
designkit only reads, and the user stores its fresh runs go to), :mod:`designkit.recommend` (``recommend_slit``),
:mod:`designkit.plots` (design charts), :mod:`designkit.fitted`, :mod:`designkit.fitted_linear`,
:mod:`designkit.fitted_forest` and :mod:`designkit.model_cache` (the fitted models as arrays, and their cache on
disk), :mod:`designkit.common` (what
the models share).
Command line: ``python -m designkit --help``.
"""

import importlib

__all__ = ["recommend_slit", "Recommendation", "OutsideSampledRegion", "FreshRunsInterrupted", "select_band", "Band",
           "OBJECTIVES", "Surrogate", "load_surrogate", "SampledRegion", "MechanismClassifier", "EfficiencyRegressor",
           "FEATURES", "MECHANISMS"]

# where each name of __all__ is defined. The modules are imported when a name (or a submodule) is first asked
# for, not by `import designkit`: an answer from fitted models in the model cache needs neither scikit-learn
# (designkit.models) nor matplotlib (designkit.plots), whose imports would take most of a cold start
_HOMES = {"recommend_slit": "recommend", "Recommendation": "recommend", "OutsideSampledRegion": "recommend",
          "FreshRunsInterrupted": "recommend", "select_band": "recommend", "Band": "recommend",
          "OBJECTIVES": "recommend", "Surrogate": "surrogate", "load_surrogate": "surrogate",
          "SampledRegion": "region", "MechanismClassifier": "models", "EfficiencyRegressor": "models",
          "FEATURES": "common", "MECHANISMS": "common"}
_SUBMODULES = ("common", "data", "fitted", "model_cache", "models", "plots", "recommend", "region", "report",
               "selection", "stores", "surrogate")


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))
