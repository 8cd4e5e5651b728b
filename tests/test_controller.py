"""The stand-in data-collection controller (ce150_reference.md section 8) on the nominal model and the truth.

The test protocol follows ce150_reference.md section 8: random set-points held 10 s each, Psi_ref in
[-35, 30] deg and Phi_ref in [-100, 100] deg; the elevation must be within a few degrees after
10 s. The three modes are the seed paper's three experiments (000, section 3.1 A2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import ConfigError
from pipeline.experiments.controller import ControllerError, ControllerGains, DataCollectionController
from pipeline.plants import CE150Nominal, CE150TruthParams, TruthRig
from pipeline.plants.ce150 import TS

DEG = math.pi / 180.0
HOLD = int(round(10.0 / TS))


def setpoints(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-35, 30, n), rng.uniform(-100, 100, n)]) * DEG


def test_tracks_on_the_nominal_model():
    plant = CE150Nominal()
    ctrl = DataCollectionController(plant)
    x = plant.initial_state()  # resting on the lower stop
    for psi_ref, phi_ref in setpoints(11, 6):
        for _ in range(HOLD):
            u = ctrl.step(float(x[1]), float(x[5]), psi_ref, phi_ref)
            assert 0.0 <= u[0] <= 1.0 and -1.0 <= u[1] <= 1.0
            x = plant.step(x, np.array(u), TS)
        assert abs(x[1] - psi_ref) < 1.0 * DEG
        assert abs(x[5] - phi_ref) < 2.0 * DEG


def test_tracks_on_the_truth_through_the_encoders():
    rig = TruthRig(CE150TruthParams(), seed=5)
    ctrl = DataCollectionController(CE150Nominal())
    for psi_ref, phi_ref in setpoints(12, 5):
        for _ in range(HOLD):
            psi, phi = rig.counts_to_rad(*rig.read_encoders())
            rig.apply(np.array(ctrl.step(psi, phi, psi_ref, phi_ref)))
            rig.advance()
        x = rig.true_state
        assert abs(x[5] - psi_ref) < 2.0 * DEG  # elevation within a few degrees after 10 s
        assert abs(x[7] - phi_ref) < 12.0 * DEG  # the azimuth is slower (cable, stiction)
        assert rig.at_stop == (False, False)


def test_mode_elevation_holds_the_tail_input():
    # Second experiment: azimuth locked, u_T = u_T0 constant, elevation tracked.
    rig = TruthRig(CE150TruthParams(), seed=1)
    rig.lock("phi", 0.0)
    ctrl = DataCollectionController(CE150Nominal())
    for psi_ref in (-20 * DEG, 10 * DEG):
        for _ in range(HOLD):
            psi, phi = rig.counts_to_rad(*rig.read_encoders())
            u_m, u_t = ctrl.step(psi, phi, psi_ref, 0.7, mode=1, u_fixed=0.03)
            assert u_t == 0.03
            rig.apply(np.array([u_m, u_t]))
            rig.advance()
        assert abs(rig.true_state[5] - psi_ref) < 2.0 * DEG
        assert rig.true_state[7] == 0.0


def test_mode_azimuth_holds_the_main_input():
    # Third experiment: elevation locked, u_M = u_M0 constant, azimuth tracked.
    rig = TruthRig(CE150TruthParams(), seed=2)
    rig.lock("psi", -15 * DEG)
    plant = CE150Nominal()
    ctrl = DataCollectionController(plant)
    u_fixed = plant.u_m_star(-15 * DEG)
    for phi_ref in (60 * DEG, -40 * DEG):
        for _ in range(2 * HOLD):
            psi, phi = rig.counts_to_rad(*rig.read_encoders())
            u_m, u_t = ctrl.step(psi, phi, 0.3, phi_ref, mode=2, u_fixed=u_fixed)
            assert u_m == u_fixed
            rig.apply(np.array([u_m, u_t]))
            rig.advance()
        assert abs(rig.true_state[7] - phi_ref) < 5.0 * DEG
        assert rig.true_state[5] == -15 * DEG


def test_fixed_inputs_are_clamped_and_feedforward_matches_plant():
    plant = CE150Nominal()
    ctrl = DataCollectionController(plant)
    assert ctrl.step(0.0, 0.0, 0.0, 0.0, mode=2, u_fixed=1.5)[0] == 1.0
    assert ctrl.step(0.0, 0.0, 0.0, 0.0, mode=1, u_fixed=-3.0)[1] == -1.0
    for psi in (-0.7, -0.2, 0.0, 0.5):
        assert ctrl.u_m_ff(psi) == pytest.approx(plant.u_m_star(psi), rel=1e-12)
        assert ctrl.u_t_ff(ctrl.u_m_ff(psi)) == pytest.approx(plant.u_t_star(plant.u_m_star(psi)), rel=1e-12)


def test_anti_windup_on_the_lower_stop():
    # Elevation locked on the lower stop with a reference far above: u_m saturates at 1 and the
    # integrator must not wind up (conditional integration); after release there is no runaway.
    ctrl = DataCollectionController(CE150Nominal())
    for _ in range(100):
        u_m, _ = ctrl.step(-45 * DEG, 0.0, 30 * DEG, 0.0)
    assert u_m == 1.0
    frozen = ctrl._i_psi  # noqa: SLF001 - the integrator state is the point of the test
    for _ in range(300):
        ctrl.step(-45 * DEG, 0.0, 30 * DEG, 0.0)
    assert ctrl._i_psi == frozen  # noqa: SLF001
    # once the output leaves saturation, integration resumes (and unwinds on a negative error)
    for _ in range(5):
        ctrl.step(31 * DEG, 0.0, 30 * DEG, 0.0)
    assert ctrl._i_psi < frozen  # noqa: SLF001


def test_bad_arguments():
    with pytest.raises(ControllerError, match=r"mode: expected one of \[0, 1, 2\], got 3"):
        DataCollectionController(CE150Nominal()).step(0.0, 0.0, 0.0, 0.0, mode=3)
    with pytest.raises(ControllerError, match="expected finite angles"):
        DataCollectionController(CE150Nominal()).step(float("nan"), 0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"ControllerGains\.kp_psi: expected a finite number >= 0, got -1"):
        ControllerGains(kp_psi=-1)
    with pytest.raises(ConfigError, match=r"ts: expected a finite number > 0 s"):
        DataCollectionController(CE150Nominal(), ts=0.0)


def test_section_8_original_gains_accepted():
    # ce150_reference.md section 8's original stand-in stays expressible (feedforward at the reference,
    # no lead); it is not the default because it does not hold the truth (docs/plants.md).
    gains = ControllerGains(kp_psi=0.4, ki_psi=0.2, kd_psi=0.4, lead_psi=0.0, kp_phi=0.06, ki_phi=0.0, kd_phi=0.01, gravity_ff="reference")
    plant = CE150Nominal()
    ctrl = DataCollectionController(plant, gains=gains)
    x = plant.initial_state()
    for _ in range(HOLD * 2):
        x = plant.step(x, np.array(ctrl.step(float(x[1]), float(x[5]), -10 * DEG, 0.0)), TS)
    assert abs(x[1] + 10 * DEG) < 2.0 * DEG
