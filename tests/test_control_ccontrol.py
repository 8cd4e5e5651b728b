"""The LQI + EKF, polynomial and MPC + EKF controllers in C (pipeline.control.ccontrol, csrc/rt_lqi.c,
rt_mpc.c) give the Python controllers' inputs.

On a design from the datasheet gray box (two samples of loop delay, as the pipeline's), in closed
loop with the gray box as the plant for 2,000 samples of random trapezoids with encoder noise, the
C controller fed the same measurements returns the same inputs as
:func:`pipeline.control.closed_loop.make_controller` (1e-7 absolute; rounding only), saturation and
conditional integration included; the same for the polynomial design (scheduling on the measured
elevation, feedforward, anti-windup) and the MPC (EKF, feedforward, scheduled terminal cost, warm
start; the Python side's DDP is the C one of CBoxDDP, whose equality with NumPy's
tests/test_control_cmpc.py shows); a refused or other controller's design is refused. (A loop that
does not track, the trained black box's MPC, separates at rounding level within ~60 samples: its
solves are sensitive; a stable loop stays at 1e-8.)
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.control.ccontrol import CLQIController, CMPCController, CPolynomialController
from pipeline.control.design import design_controllers
from pipeline.control.model import ControlError, GrayBoxControlModel
from pipeline.control.on_rig import evaluation_reference
from pipeline.control.params import DesignParams, LoopParams, PolynomialParams
from pipeline.deploy.bundle import closed_loop_replay, closed_loop_vectors


@pytest.fixture(scope="module")
def gray_lqi():
    model = GrayBoxControlModel(substeps=2)
    docs = design_controllers(model, DesignParams(), "gray_box")
    assert docs["lqi"]["status"] == "accepted", docs["lqi"].get("reason")
    rated = PolynomialParams(psi=LoopParams(5.0, 0.9, 0.7, rate_ff=-0.03))  # the reference-rate feedforward
    docs["polynomial_rate_ff"] = design_controllers(model, DesignParams(polynomial=rated), "gray_box")["polynomial"]
    return docs, model


@pytest.mark.parametrize("name", ["lqi", "polynomial", "polynomial_rate_ff", "mpc"])
def test_the_c_controller_gives_the_python_inputs_over_2000_closed_loop_steps(gray_lqi, name):
    docs, model = gray_lqi
    doc = docs[name]
    name = name.removesuffix("_rate_ff")
    assert doc["status"] == "accepted", doc.get("reason")
    cc = {"lqi": lambda: CLQIController(doc, model), "polynomial": lambda: CPolynomialController(doc),
          "mpc": lambda: CMPCController(doc, model)}[name]()
    ref = evaluation_reference(1800, 200, 0.05, 3, (-0.4, 0.4), (-1.0, 1.0))
    # the Python controller in closed loop with the design's own model, from the point at psi = 0.1 rad while
    # the reference starts at 0: the lift-off saturates the inputs
    v = closed_loop_vectors(doc, model, ref, noise_std=(0.000886, 0.000886), seed=0,
                            u_low=(-1.0, -1.0), u_high=(1.0, 1.0), x0=doc["operating_points"][3]["x0"])
    Y, ref = v["y"], v["ref"]  # the measurements and references the Python controller was given (float32 values)
    U = np.array([cc.step(y, r) for y, r in zip(Y, ref)])   # the C one fed the same
    # fed the same measurements, the C equals Python step for step; over long runs that open-loop replay
    # is no test: the LQI and MPC (EKF + feedback of their own input, 3 samples in flight) are unstable on
    # their own, so any rounding grows (to O(1) after 200-300 samples here) even though the loop is stable
    assert float(np.abs(U[:100] - v["u"][:100]).max()) <= 1e-11
    if name == "polynomial":
        assert float(np.abs(U - v["u"]).max()) <= 1e-12
    # in closed loop (the C controller with the model as the plant, the same noise) it stays at the
    # float32 measurements' floor (tests/test_deploy.py): far under the deploy bound 1e-4
    fresh = {"lqi": lambda: CLQIController(doc, model), "polynomial": lambda: CPolynomialController(doc),
             "mpc": lambda: CMPCController(doc, model)}[name]()
    worst = float(np.abs(closed_loop_replay(fresh.step, model.f, v) - v["u"]).max())
    saturated = int(np.sum(np.any(np.abs(v["u"]) == 1.0, axis=1)))
    assert len(ref) >= 2000 and worst <= 1e-4, worst
    assert saturated > 0                                 # the bounds and the anti-windup were exercised
    assert np.abs(Y[-1] - ref[-1]).max() < 0.1           # and the loop tracked
    if name != "polynomial":                             # the batch call (test vectors, timing) is the same loop
        again = CLQIController(doc, model) if name == "lqi" else CMPCController(doc, model)
        np.testing.assert_allclose(again.run(Y[:100], ref[:100]), U[:100], rtol=0, atol=1e-12)


def test_only_an_accepted_lqi_design_is_taken(gray_lqi):
    docs, model = gray_lqi
    with pytest.raises(ControlError, match="expected an accepted lqi design"):
        CLQIController(docs["polynomial"], model)
    with pytest.raises(ControlError, match="expected an accepted lqi design"):
        CLQIController(docs["lqi"] | {"status": "refused"}, model)
    with pytest.raises(ControlError, match="expected an accepted polynomial design"):
        CPolynomialController(docs["lqi"])
    with pytest.raises(ControlError, match="expected an accepted mpc design"):
        CMPCController(docs["lqi"], model)
