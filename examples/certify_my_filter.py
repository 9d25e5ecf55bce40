"""Certify your own filter on your own plant: a point robot, two discs and a speed limit (three
barriers, relative degrees 2, 2, 1), a true plant with unknown damping and an actuator bias from a
random time on; the nominal filter against its fault-tolerant form, 1000 runs (``--quick``: 20).

    python examples/certify_my_filter.py [--quick] [--out DIR]
"""

import sys

import casadi as ca

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.campaign import Campaign, run_campaign
from gpsafe.faults import ActuatorFault
from gpsafe.scenario import Scenario

x, u, c = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("c")  # position, velocity; u = acceleration
robot = ControlAffineSystem(x, u, ca.vertcat(x[2:], -c * x[2:]), ca.vertcat(ca.SX(2, 2), ca.SX.eye(2)),
                            params=[(c, 0.0)], u_bounds=[(-2, 2), (-2, 2)])  # fmt: skip
SAFETY = {"disc1": (x[0] - 3) ** 2 + (x[1] - 0.2) ** 2 - 1, "disc2": (x[0] - 6) ** 2 + (x[1] + 0.5) ** 2 - 0.8,
          "speed": 1.5**2 - x[2] ** 2 - x[3] ** 2}  # fmt: skip


def scenario() -> Scenario:  # what varies: start, damping, bias size and onset (uniform in the box)
    def realise(v):
        return {"x0": [v["px"], v["py"], 0, 0], "params": {"c": v["c"]},
                "fault": ActuatorFault(v["onset"], bias=[v["bias"], 0.0])}  # fmt: skip

    space = {"px": (-0.5, 0.5), "py": (-0.5, 0.5), "c": (0.0, 0.3), "onset": (1.0, 4.0), "bias": (0.0, 0.6)}
    return Scenario("robot", robot, robot, SAFETY, 8.0, 0.05, [0, 0, 0, 0], space=space, realise=realise)


def reference(t, x):  # go to (9, 0)
    return ca.vertcat(9 - x[0] - 1.5 * x[2], -x[1] - 1.5 * x[3])


def nominal(sc: Scenario):
    return safety_filter(sc.nominal, sc.safety, reference=reference, alphas=2.0)


def fault_tolerant(sc: Scenario):  # the bias margin ||b|| du_max, du_max = the largest bias
    return safety_filter(sc.nominal, sc.safety, "ft-hocbf", du_max=0.6, reference=reference, alphas=2.0)


if __name__ == "__main__":
    me, out = f"{__file__}:", sys.argv[sys.argv.index("--out") + 1] if "--out" in sys.argv else "out/certify"
    campaign = Campaign("my-filter", [me + "scenario"], [me + "nominal", me + "fault_tolerant"],
                        seeds=20 if "--quick" in sys.argv else 1000, rho=0.01)  # fmt: skip
    run_campaign(campaign, out)
    print(open(f"{out}/report.md").read().split("## Options")[0])
