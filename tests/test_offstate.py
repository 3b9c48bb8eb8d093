"""The MR device's off-state yield force (params.mr_offstate_yield_N; dynamics.offstate_command) and the ride
task's device presets (ride.DEVICE_PRESETS)."""
import numpy as np
import pytest

from crashseat_env.physics import params as P
from crashseat_env.physics import ride
from crashseat_env.physics import rollout as ro


def _summary(r):
    s = r.summary
    return np.concatenate([s.peak_lumbar_N, s.stroke_max_m])


def test_default_is_no_offstate_yield():
    p = P.make_params(occupant=["5F", "95M"], absorber="mrea")
    assert np.all(p.mr_offstate_yield_N == 0.0) and P.MR_OFFSTATE_YIELD_N == 0.0
    from crashseat_env.physics import dynamics as dyn
    assert not dyn.build_model(p).any_offstate                    # the crash task's path, untouched


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_offstate_yield_floors_the_command(backend):
    """A device with an off-state yield Y behaves as the ideal device commanded max(command, Y): at 0 command it
    is the ideal device at Y, and a command above Y is unchanged; the FLEA ignores it."""
    y = 2500.0
    kw = dict(occupant=["5F", "50M", "95M"], pulse=["paper", "sled", "severe"], absorber="mrea")
    with_yield = ro.rollout(P.make_params(mr_offstate_yield_N=y, **kw), force_N=[0.0, 1000.0, 6000.0],
                            horizon_s=0.15, backend=backend)
    ideal = ro.rollout(P.make_params(**kw), force_N=[y, y, 6000.0], horizon_s=0.15, backend=backend)
    np.testing.assert_array_equal(_summary(with_yield), _summary(ideal))
    flea = dict(kw, absorber="passive")
    np.testing.assert_array_equal(_summary(ro.rollout(P.make_params(mr_offstate_yield_N=y, **flea), horizon_s=0.15,
                                                      backend=backend)),
                                  _summary(ro.rollout(P.make_params(**flea), horizon_s=0.15, backend=backend)))


def test_offstate_yield_holds_the_suspension_in_flight():
    """On the flight suspension a yield above the floor's inertial force sticks the seat to the floor: the seat's
    acceleration is then the floor's (SEAT near 100 %), while the ideal device isolates."""
    from crashseat_env.reports import ride_results as rr
    from crashseat_env.baselines.ride import RidePassive

    scen = [{"occupant": "50M", "pulse": "paper"}] * 2
    aw = {}
    for y in (0.0, 200.0):
        f = rr.run_ride(RidePassive(), scen, crash_probability=0.0, segment_s=1.2, seed=3,
                        env_kwargs={"ride_settle_s": 0.6, "device": {"mr_offstate_yield_N": y}})
        aw[y] = np.asarray(f["ride_seat_pct"])
    assert np.all(aw[0.0] < 30.0) and np.all(aw[200.0] > 90.0)


def test_bad_offstate_yield_is_refused_by_name():
    with pytest.raises(ValueError, match="mr_offstate_yield_N"):
        P.make_params(absorber="mrea", mr_offstate_yield_N=-1.0)
    with pytest.raises(ValueError, match="mr_offstate_yield_N must be at most mr_max_force_N"):
        P.make_params(absorber="mrea", mr_offstate_yield_N=2e4)


def test_device_presets():
    assert ride.device_params(None) == {}
    assert ride.device_params("ideal") == {"mr_viscous": 300.0, "mr_offstate_yield_N": 0.0}
    y = ride.device_params("mr-yield")["mr_offstate_yield_N"]
    assert y == pytest.approx(P.MR_MAX_FORCE_N * 0.1 / 100.0)             # 0.1 kPa over 100 kPa of 15 kN
    assert ride.device_params({"preset": "mr-yield", "mr_viscous": 100.0}) == {"mr_viscous": 100.0,
                                                                               "mr_offstate_yield_N": y}
    with pytest.raises(ValueError, match="unknown device preset 'soft'"):
        ride.device_params("soft")
    with pytest.raises(ValueError, match="unknown device key"):
        ride.device_params({"c0": 30.0})
    with pytest.raises(ValueError, match="mr_viscous"):
        ride.device_params({"mr_viscous": -3.0})
