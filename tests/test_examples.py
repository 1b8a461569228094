"""The examples of ``examples/`` run as written: the quick-start script, its notebook, a user's rig to a report."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest

from fsms_design.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_quickstart_script(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    ns = runpy.run_path(str(EXAMPLES / "quickstart.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert (tmp_path / "quickstart.png").stat().st_size > 10_000
    assert f"verdict: {ns['sim'].verdict.status.value}" in out
    # The snippet's objects are what the issue promises.
    assert ns["rig"].link.mass == 0.5 and ns["model"].modes == 2 and ns["design"].method == "lqr"
    assert ns["sim"].t[-1] == pytest.approx(10.0)


def test_quickstart_notebook(tmp_path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")  # the kernel (without these the script twin above still runs the snippet)
    nb = nbformat.read(EXAMPLES / "quickstart.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "\n".join(o.get("text", "") + o.get("data", {}).get("text/plain", "") for o in outputs)
    assert "Design('lqr', 'unitau', 2 modes" in text and "verdict:" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure is displayed


def test_user_rig_writes_a_report(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys) -> None:
    # The VM path (no compilation of this rig's loop in the test suite) over a short run.
    monkeypatch.setenv("FSMS_DESIGN_COMPILE", "0")
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text((EXAMPLES / "my_rig.toml").read_text())
    out = tmp_path / "report"
    ns = runpy.run_path(str(EXAMPLES / "user_rig.py"))
    page = ns["main"]([str(rig_file), "--duration", "2", "--out", str(out)])
    assert page == out / "report.html"
    html = page.read_text()
    assert "beam.length" in html and "<svg" in html and "Simulation verdict" in html
    assert sorted(p.name for p in out.iterdir()) == ["gains.json", "report.html", "simulation.csv",
                                                     "simulation.npz", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["backend"] == "casadi"
    capsys.readouterr()
    # The gains file it writes is a regression baseline for that rig file.
    assert main(["regress", str(out / "gains.json"), "--config", str(rig_file)]) == 0
