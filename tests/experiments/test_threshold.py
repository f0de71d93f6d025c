"""Algorithm 2's default Th is what its derivation gives (4 sigma of the undisturbed residual, 3 significant
digits), recomputed from seeded flights."""

from __future__ import annotations

import pytest

from sphere_mpc.experiments import threshold
from sphere_mpc.params import Params


@pytest.mark.slow
def test_default_threshold_is_four_sigma_of_the_undisturbed_residual():
    got = threshold.derive()
    mp = Params().mpc
    assert got["samples"] > 3000
    assert mp.disturbance_threshold_rad_s2 == pytest.approx(got["rate_rad_s2"], rel=5e-3)
    assert mp.disturbance_threshold_z_m_s2 == pytest.approx(got["z_m_s2"], rel=5e-3)


def test_the_derivation_flights_are_undisturbed_and_disjoint_from_other_seeds():
    for sc in threshold.scenarios():
        assert sc.kind in ("hover", "tracking") and not sc.all_disturbances()
        assert sc.wind.gust_std_m_s == 0.0 and 40_000 < sc.seed < 50_000
