"""Quick start: tune vibration-control gains for the paper's rig and check them on the realistic loop.

Run it from anywhere (``python examples/quickstart.py``); it prints the design, the loop
prediction and the simulation's verdict, and writes ``quickstart.png`` in the current folder.
"""

import fsms_design as fd

rig = fd.load_rig("unitau", link={"mass": 0.5})   # preset or TOML path, optional overrides
model = fd.Model(rig, modes=2)                      # .modal(), .linearize("design") -> control.StateSpace
design = fd.tune(model, "lqr", zeta=0.05)           # .K, .G_P, .G_D, .poles, .damping_ratios, .to_json()
sim = fd.simulate(design, duration=10.0)            # realistic loop; .t, .tip_deflection, .joint_angle, .voltage, ...
fig = sim.plot()                                    # a matplotlib Figure; never calls show()

if __name__ == "__main__":
    print(rig)
    print(model)
    print(design)
    print("K =", design.K)
    print("closed-loop damping ratios on the design model:", design.damping_ratios)
    print(fd.predict(design))                       # the exact linear prediction of the sampled loop
    print(sim)
    print("verdict:", sim.verdict.status.value, "-", sim.verdict.reason)
    fig.savefig("quickstart.png", dpi=120)
    print("figure written to quickstart.png")
