"""Load a rig from your own TOML file, tune gains for it, check them on the realistic loop, write a report.

    python examples/user_rig.py [RIG.toml] [--modes N] [--zeta Z] [--out FOLDER]

Without a file it uses ``my_rig.toml`` beside this script.  The report folder gets
``report.html`` (the rig's values with units and assumptions, the design, the loop
prediction beside the simulation, the response figure), ``gains.json`` (a ``tune --out``
file: ``fsms-design regress gains.json --config RIG.toml`` tells later whether the code and
the rig still give these gains) and the simulation's series (CSV, NPZ, summary).
"""

from __future__ import annotations

import argparse
import html
import io
from pathlib import Path

import fsms_design as fd
from fsms_design.io import write_text_atomic
from fsms_design.prediction import LoopPrediction


def report_page(rig: fd.Rig, design: fd.Design, pred: LoopPrediction, sim: fd.Simulation, figure_svg: str) -> str:
    """The report as one self-contained HTML page."""
    esc = html.escape
    rows = "".join(
        f"<tr><td>{esc(r['key'])}</td><td>{esc(str(r['value']))}</td><td>{esc(r['unit'])}</td>"
        f"<td>{esc(r['assumption'] or '')}</td></tr>" for r in rig.describe())
    modes = "".join(
        f"<tr><td>{m.index}{'' if m.designed else ' (unmodelled)'}</td><td>{m.frequency_rad_s:.4g}</td>"
        f"<td>{m.damping_ratio:.4f}</td></tr>" for m in pred.modes)
    gains = ", ".join(f"{name} {k:.4g}" for name, k in zip(design.result.states, design.K, strict=True))
    measured = "n/a" if sim.damping is None else f"{sim.damping:.4f}"
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{esc(rig.name)}: {esc(design.method)} design</title></head>
<body>
<h1>{esc(design.method)} design for {esc(rig.name)}</h1>
<p>{design.model.modes} assumed modes, target damping ratio {design.zeta:g}; on the design model the least damped
beam mode reaches {design.result.achieved_min_damping:.4f} (verdict {esc(design.verdict.status.value)}).</p>
<p>Gains (u = ddq_r = -K x): {esc(gains)}</p>
<h2>On the realistic loop</h2>
<p>Simulation verdict: <b>{esc(sim.verdict.status.value)}</b> {esc(sim.verdict.reason)}.
Measured damping ratio {measured}; predicted least damped beam mode {pred.least_damped_zeta:.4f}
({'stable' if pred.stable else 'UNSTABLE'} loop, truth plant of {pred.plant_modes} modes).</p>
<table><tr><th>plant mode</th><th>frequency [rad/s]</th><th>predicted damping ratio</th></tr>{modes}</table>
{figure_svg}
<h2>Rig</h2>
<table><tr><th>key</th><th>value</th><th>unit</th><th>assumption</th></tr>{rows}</table>
</body></html>
"""


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rig", nargs="?", default=str(Path(__file__).with_name("my_rig.toml")), help="rig TOML file")
    parser.add_argument("--modes", type=int, default=2, help="assumed modes of the design (default 2)")
    parser.add_argument("--zeta", type=float, default=0.05, help="target damping ratio (default 0.05)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time [s] (default 10)")
    parser.add_argument("--out", default="user-rig-report", help="report folder (default user-rig-report)")
    args = parser.parse_args(argv)

    rig = fd.load_rig(args.rig)
    model = fd.Model(rig, modes=args.modes)
    design = fd.tune(model, "lqr", zeta=args.zeta)
    pred = fd.predict(design)
    sim = fd.simulate(design, duration=args.duration)

    out = Path(args.out)
    sim.save(out)                                   # simulation.csv, simulation.npz, summary.json
    design.save(out / "gains.json")                 # for `fsms-design regress` and `simulate --gains`
    svg = io.StringIO()
    sim.plot().savefig(svg, format="svg")
    page = write_text_atomic(out / "report.html", report_page(rig, design, pred, sim, svg.getvalue()))
    print(f"{design}\n{pred}\n{sim}\nreport written to {page}")
    return page


if __name__ == "__main__":
    main()
