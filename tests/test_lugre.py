"""lugre: the LuGre-observer compensator and the presliding test that gives its bristles. The
observer's deflection follows the stand-in's bristles; the test recovers sigma0 where there is
presliding and says so where there is none (the nominal Karnopp rig)."""

import numpy as np
import pytest

from core.control import vectors as V
from core.experiments.presliding import lugre_gains, presliding_test, static_curve
from core.experiments.track import track
from core.loop import ClosedLoop, LoopConfig
from core.params import GAIN_SETS, NOMINAL_FRICTION
from core.standin import kernel as K
from core.standin import make_effect
from core.standin.scenarios import build_standin

BRISTLES = build_standin(None, (make_effect("dynamic_friction", sigma0_A_per_rev=60.0),), spread=False, noise=False)


def test_presliding_test_recovers_sigma0_on_a_stand_in_with_bristles():
    pre = presliding_test(BRISTLES)
    assert pre.presliding and pre.displacement_rev > 1e-4
    assert pre.sigma0_A_per_rev == pytest.approx(60.0, rel=0.1)
    assert pre.sigma1_A_per_rps > 0.0


def test_presliding_test_says_the_nominal_rig_has_none():
    pre = presliding_test(None)
    assert not pre.presliding and pre.sigma0_A_per_rev is None
    assert "no presliding" in pre.message and "Karnopp" in pre.message
    with pytest.raises(ValueError, match="no presliding"):
        lugre_gains(NOMINAL_FRICTION, pre)


def test_the_observer_follows_the_bristles_and_beats_the_static_network_there():
    pre = presliding_test(BRISTLES)
    g = lugre_gains(NOMINAL_FRICTION, pre)
    loop = ClosedLoop(LoopConfig(controller="lugre", gains=g, standin=BRISTLES))
    z_ss = NOMINAL_FRICTION.F_C_A / g.sigma0
    errs = []
    for _ in range(40):
        loop.run(500)
        errs.append(abs(loop.cs[V.S_Z] - loop._xs[K.X_Z]))
    assert max(errs[10:]) < 0.1 * z_ss, errs
    lugre = track("lugre", g, cycles=2, standin=BRISTLES).mean_rms_rps
    nfl = track("nfl", cycles=2, standin=BRISTLES).mean_rms_rps
    assert lugre < 0.6 * nfl, (lugre, nfl)


def test_static_curve_recovers_the_tustin_parameters():
    f = NOMINAL_FRICTION
    w = np.concatenate([np.geomspace(0.05, 15, 40), -np.geomspace(0.05, 15, 40)])
    c = static_curve(w, f.force_A(w))
    assert pytest.approx(f.F_S_A, rel=1e-3) == c.F_S_A and pytest.approx(f.F_C_A, rel=1e-3) == c.F_C_A
    assert c.omega_s_rps == pytest.approx(f.omega_s_rps, rel=1e-2)
    assert c.F_v_A_per_rps == pytest.approx(f.F_v_A_per_rps, rel=1e-2)
    assert GAIN_SETS["exp"]["lugre"].kp == GAIN_SETS["exp"]["nfl"].kp
