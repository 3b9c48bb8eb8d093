"""How the Table 2 body elements follow the occupant's size (``make_params(element_scaling=...)``)."""
import numpy as np
import pytest

from crashseat_env.physics.params import PRESET_MASS_KG, PRESET_NAMES, TABLE2, make_params
from crashseat_env.reports.validate import frequency_response

ELEMENTS = ("cervical", "thoracic", "lumbar", "buttocks")


def test_the_default_is_table_2_for_every_size_and_the_50m_is_the_same_under_every_scaling():
    default = make_params(occupant=list(PRESET_NAMES) + [60.0, 120.0])
    for key, value in TABLE2.items():
        assert np.all(getattr(default, key) == value), key
    for scaling in ("report", "mass", "mertz"):
        p = make_params(occupant="50M", element_scaling=scaling)
        assert all(getattr(p, key)[0] == value for key, value in TABLE2.items()), scaling


@pytest.mark.parametrize("scaling, k_exp, c_exp", [("mass", 1.0, 1.0), ("mertz", 1 / 3, 2 / 3)])
def test_scaled_elements_follow_the_mass_ratio_and_the_boot_does_not(scaling, k_exp, c_exp):
    p = make_params(occupant=["5F", 95.0], element_scaling=scaling)
    ratio = np.array([PRESET_MASS_KG["5F"], 95.0]) / PRESET_MASS_KG["50M"]
    for name in ELEMENTS:
        np.testing.assert_allclose(getattr(p, f"k_{name}"), TABLE2[f"k_{name}"] * ratio ** k_exp, rtol=1e-12)
        np.testing.assert_allclose(getattr(p, f"c_{name}"), TABLE2[f"c_{name}"] * ratio ** c_exp, rtol=1e-12)
    assert np.all(p.k_boot == TABLE2["k_boot"]) and np.all(p.c_boot == TABLE2["c_boot"])


def test_an_override_wins_and_a_bad_scaling_is_refused_by_name():
    p = make_params(occupant="5F", element_scaling="mass", k_lumbar=1.0e5)
    assert p.k_lumbar[0] == 1.0e5 and p.c_lumbar[0] < TABLE2["c_lumbar"]
    with pytest.raises(ValueError, match="element_scaling must be one of report, mass, mertz, got 'stiff'"):
        make_params(element_scaling="stiff")


def test_mass_scaling_narrows_the_spread_of_the_sth_peaks_over_sizes():
    """Table 2 on every size makes the STH peak rise with mass; scaled with mass the sizes come together."""
    peaks = {s: [frequency_response(o, element_scaling=s)["peak_magnitude"] for o in PRESET_NAMES]
             for s in ("report", "mass")}
    assert peaks["report"][0] < peaks["report"][1] < peaks["report"][2]
    assert np.ptp(peaks["mass"]) < 0.5 * np.ptp(peaks["report"])
