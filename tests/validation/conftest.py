"""Shared by the validation tier (``python -m pytest -m validation -n 2 --dist loadgroup``): the scene runs that
more than one check reads, made once per session into a fresh folder, so that every check measures the engine
of this work tree and nothing left by an earlier run."""
import pytest

from benchmarks import validation_tier as tier


@pytest.fixture(scope="session")
def tier_work(tmp_path_factory):
    return tmp_path_factory.mktemp("validation_tier")


@pytest.fixture(scope="session")
def undisturbed_theta35(tier_work):
    """The undisturbed run at θ = 35° (θ/φ = 1.17), ``quick``, seed 1: the θ = 35° front of Table 4 and the
    reference (K(t), m_base) of the Fig. 15 cases. Tests that read it carry ``xdist_group("theta35")`` so that
    ``--dist loadgroup`` keeps them on one worker and the run is made once."""
    return tier.undisturbed_run(tier.FIG15_THETA, tier_work / "undisturbed_theta35")
