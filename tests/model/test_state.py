"""The state layout: accessors are views on the documented entries, for one state and for a series."""

import numpy as np

from sphere_mpc.model import state as st


def test_accessors_name_the_documented_entries():
    x = st.make_state(position_m=(1, 2, 3), velocity_m_s=(4, 5, 6), quaternion=(2, 0, 0, 0),
                      body_rates_rad_s=(7, 8, 9), rotor_speeds_rad_s=(10, 11, 12, 13), state_of_charge=0.5,
                      polarisation_voltage_v=0.25)
    # the layout written out by hand (module docstring), independent of the X_* constants
    expected = np.array([1, 2, 3, 4, 5, 6, 1, 0, 0, 0, 7, 8, 9, 10, 11, 12, 13, 0.5, 0.25], dtype=float)
    assert np.array_equal(x, expected)
    assert st.altitude_m(x) == 3 and st.vertical_rate_m_s(x) == 6
    assert np.array_equal(st.body_rates_rad_s(x), [7, 8, 9]) and np.array_equal(st.quaternion(x), [1, 0, 0, 0])
    assert st.state_of_charge(x) == 0.5 and st.polarisation_voltage_v(x) == 0.25
    assert st.N_RIGID + 4 + 2 == st.N_STATE


def test_accessors_work_on_series_and_are_views():
    xs = np.stack([st.make_state(position_m=(0, 0, z)) for z in (1.0, 2.0, 3.0)])
    assert np.array_equal(st.altitude_m(xs), [1.0, 2.0, 3.0])
    assert st.position_m(xs).shape == (3, 3) and st.rotor_speeds_rad_s(xs).shape == (3, 4)
    st.body_rates_rad_s(xs)[1] = (0.1, 0.2, 0.3)
    assert np.array_equal(xs[1, 10:13], [0.1, 0.2, 0.3])
