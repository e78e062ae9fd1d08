import math

import numpy as np
import pytest

from gnc.held_moment import HeldMoment


def test_the_filter_is_a_first_order_lag_of_the_moment():
    """A constant moment taken every 0.02 s with tau 1 s: after n steps the filter holds
    m (1 - (1 - 0.02)^n), the discrete first-order lag; ready after one time constant."""
    h = HeldMoment(1.0)
    key = object()
    for n in range(1, 121):
        h.update(key, 3.0e4, -1.0e4, 0.02, True)
        f = 1.0 - (1.0 - 0.02) ** n
        assert h.pitch_nm == pytest.approx(3.0e4 * f, rel=1e-12)
        assert h.yaw_nm == pytest.approx(-1.0e4 * f, rel=1e-12)
        assert h.ready_for(key) == (n * 0.02 >= 1.0 - 1e-12)
    assert not h.ready_for(object())


def test_a_new_model_restarts_it_and_steps_not_to_learn_from_leave_it():
    h = HeldMoment(0.5)
    a, b = object(), object()
    for _ in range(50):
        h.update(a, 1.0e4, 2.0e4, 0.02, True)
    held = (h.pitch_nm, h.yaw_nm)
    assert h.ready_for(a) and not h.ready_for(b)
    h.update(a, -5.0e4, 0.0, 0.02, False)  # a maneuver, an unmet axis
    h.update(a, math.nan, 0.0, 0.02, True)  # a corrupt command
    assert (h.pitch_nm, h.yaw_nm) == held
    h.update(b, 7.0e3, 0.0, 0.02, False)  # another model: what was held was the old one's
    assert (h.pitch_nm, h.yaw_nm) == (0.0, 0.0) and not h.ready_for(b)


def test_off_is_never_ready():
    h = HeldMoment(0.0)
    for _ in range(100):
        h.update(None, 1.0, 1.0, 0.02, True)
    assert not h.ready_for(None) and (h.pitch_nm, h.yaw_nm) == (0.0, 0.0)


def test_near_its_ceiling_the_turn_balances_to_the_held_moment(nominal_fsw):
    """A flight software on a model with one engine locked out, the turn at its ceiling
    and a moment held for a time constant: guidance's balanced share is the LP's to that
    moment (less the model's moment bias), not to zero; away from the ceiling it is the
    zero-moment one."""
    from gnc.feasibility import balanced_range

    fsw = nominal_fsw
    fsw.locked_out[0] = True
    fsw.step()
    lit = np.flatnonzero(~fsw.locked_out)
    q = fsw._q_eff
    _, hi0 = balanced_range(q, lit, fsw.geom.throttle_min, fsw.geom.throttle_max)
    full = float(q[0, lit].sum())
    assert fsw.guidance.balanced_share == pytest.approx(hi0 / full, rel=1e-12)
    key = fsw._lit_set_cache
    for _ in range(100):
        fsw.held_moment.update(key, 1.5e4, -0.5e4, 0.02, True)
    assert fsw.held_moment.ready_for(key)
    held = np.array([fsw.held_moment.pitch_nm, fsw.held_moment.yaw_nm])
    # Away from the ceiling: unchanged.
    fsw.guidance._throttle = 0.5
    fsw._update_balanced_share(~fsw.locked_out, q, full)
    assert fsw.guidance.balanced_share == pytest.approx(hi0 / full, rel=1e-12)
    assert fsw.ceiling_trims == 0
    # At it: the LP to the held moment.
    fsw.guidance._throttle = fsw.guidance._turn_ceiling(fsw.guidance.balanced_share)
    fsw._update_balanced_share(~fsw.locked_out, q, full)
    _, hi = balanced_range(q, lit, fsw.geom.throttle_min, fsw.geom.throttle_max,
                           held - fsw._bias_of_model()[1:])
    assert fsw.ceiling_trims == 1
    assert fsw.guidance.balanced_share == pytest.approx(hi / full, rel=1e-12)
    assert hi != pytest.approx(hi0, rel=1e-4)
    # A new model: the moment held on the old one is not used.
    fsw.locked_out[1] = True
    fsw._ceiling_trim_next_s = -np.inf
    fsw.step()
    lit2 = np.flatnonzero(~fsw.locked_out)
    _, hi2 = balanced_range(fsw._q_eff, lit2, fsw.geom.throttle_min, fsw.geom.throttle_max)
    assert fsw.ceiling_trims == 1
    assert fsw.guidance.balanced_share == pytest.approx(hi2 / float(fsw._q_eff[0, lit2].sum()),
                                                        rel=1e-12)
