"""The built wheel carries the presets and the study definitions and works outside the checkout.

The wheel is built offline from this source tree (``pip wheel --no-build-isolation``: the
``dev`` extra brings setuptools and wheel), installed by pip into a fresh virtual
environment (its dependencies reached from this one, so no network) and run from an empty
folder -- so neither ``./studies`` nor the source tree can be what makes it work (the test
checks that the import really comes from the installed copy).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDY_FILES = sorted(p.name for p in (ROOT / "studies").glob("*.toml"))
PRESET_FILES = sorted(p.name for p in (ROOT / "fsms_design" / "presets").glob("*.toml"))


def source_files() -> list[str]:
    """The files git tracks (with the working tree's content), else the tree without build products."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        return [n for n in out.decode().split("\0") if n and (ROOT / n).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {".venv", "build", ".git", "reports", ".fsms-cache"}
        return [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                if p.is_file() and not skip & set(p.relative_to(ROOT).parts)]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from a copy of this tree's source files (no stale ``build/``, nothing written here)."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for rel in source_files():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                           "--no-index", "-w", str(out), str(src)], capture_output=True, text=True)
    if proc.returncode != 0 and "No module named" in proc.stderr:
        pytest.skip(f"cannot build a wheel offline here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("fsms_design-*.whl")
    return path


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh virtual environment with the wheel installed by pip (console script included).

    Offline: its dependencies are this environment's, reached through a ``.pth`` line (a
    ``.pth`` in a folder named that way is not processed, so this environment's editable
    install of the package is not visible there; the first test checks it).
    """
    root = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True)
    python = root / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    Path(site, "_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True)
    return root


def run_in(venv: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``ARGS[0]`` of the venv's ``bin/`` (``python``, ``fsms-design``) with ``ARGS[1:]``, in ``cwd``."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(venv / "bin" / args[0]), *args[1:]], cwd=cwd, env={**env, "OMP_NUM_THREADS": "1"},
                          capture_output=True, text=True, timeout=600)


def test_wheel_carries_presets_and_studies(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert len(STUDY_FILES) >= 8 and len(PRESET_FILES) >= 2  # an empty glob would pass vacuously
    for name in STUDY_FILES:
        assert f"fsms_design/studies/definitions/{name}" in names
    for name in PRESET_FILES:
        assert f"fsms_design/presets/{name}" in names
    assert "fsms_design/py.typed" in names
    # Byte-identical copies of the source definitions (the top-level studies/ stays the source).
    with zipfile.ZipFile(wheel) as zf:
        for name in STUDY_FILES:
            assert zf.read(f"fsms_design/studies/definitions/{name}") == (ROOT / "studies" / name).read_bytes()
    assert not [n for n in names if n.startswith(("tests/", "studies/", "examples/"))]


def test_installed_package_lists_and_runs_studies_from_an_empty_folder(venv: Path, tmp_path: Path) -> None:
    where = run_in(venv, tmp_path, "python", "-c", "import fsms_design; print(fsms_design.__file__)")
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout + where.stderr
    listed = run_in(venv, tmp_path, "fsms-design", "study", "--list", "--json")
    assert listed.returncode == 0, listed.stderr
    assert set(json.loads(listed.stdout)) == {Path(n).stem for n in STUDY_FILES}  # name -> title
    run = run_in(venv, tmp_path, "fsms-design", "study", "modal-convergence", "--quick", "--jobs", "1", "--no-cache",
                 "--out", "OUT")
    assert run.returncode == 0, run.stderr
    page = tmp_path / "OUT" / "modal-convergence" / "index.html"
    assert page.stat().st_size > 10_000 and (tmp_path / "OUT" / "index.html").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["OUT"]  # nothing else written in the folder


def test_quickstart_runs_from_the_installed_package(venv: Path, tmp_path: Path) -> None:
    # The snippet (examples/quickstart.py) in an empty folder against the wheel's copy.
    script = tmp_path / "quickstart.py"
    script.write_text((ROOT / "examples" / "quickstart.py").read_text())
    proc = run_in(venv, tmp_path, "python", str(script))
    assert proc.returncode == 0, proc.stderr
    assert "Design('lqr', 'unitau', 2 modes" in proc.stdout and "verdict:" in proc.stdout
    assert (tmp_path / "quickstart.png").stat().st_size > 10_000
