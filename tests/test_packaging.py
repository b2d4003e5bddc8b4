"""The three top-level folders are installed only as sub-packages of pmt_lab.

Guards the setuptools ``package-dir`` mapping: an unlisted sub-package silently goes
missing from the wheel, and nothing named ``drivers``, ``protocols`` or ``simulators``
may ever be importable from site-packages.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAPPED = {
    "pmt_lab": "pmt_lab",
    "drivers": "pmt_lab.drivers",
    "protocols": "pmt_lab.protocols",
    "simulators": "pmt_lab.simulators",
}


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def _package_folders() -> set[str]:
    names = set()
    for folder, package in MAPPED.items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder)
            names.add(".".join([package, *rel.parts]))
    return names


def test_every_package_folder_is_listed_in_pyproject() -> None:
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    assert _package_folders() == listed


def test_package_dir_maps_the_top_level_folders() -> None:
    mapping = _pyproject()["tool"]["setuptools"]["package-dir"]
    assert mapping == {package: folder for folder, package in MAPPED.items()}


def test_no_namespace_folders_hide_in_the_packages() -> None:
    """Every folder holding Python files has an __init__.py (else it is left out)."""
    for folder in MAPPED:
        for py in (REPO / folder).rglob("*.py"):
            if "__pycache__" in py.parts:
                continue
            assert (py.parent / "__init__.py").exists(), f"{py.parent} has no __init__.py"


@pytest.mark.slow
def test_wheel_installs_only_pmt_lab(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in ["pyproject.toml", "README.md", *MAPPED]:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(path, src / name)
    dist = tmp_path / "dist"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(dist),
            str(src),
        ],
        check=True,
        cwd=tmp_path,
    )
    (wheel,) = dist.glob("pmt_lab-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "-q",
            "--no-deps",
            str(wheel),
        ],
        check=True,
    )
    # Third-party dependencies come from this test's environment through PYTHONPATH, which
    # runs no .pth files, so the development install's editable finder stays out.
    env = {
        "PATH": f"{venv / 'bin'}:{os.environ['PATH']}",
        "PYTHONPATH": sysconfig.get_paths()["purelib"],
        "HOME": str(tmp_path),
    }
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = (
        "import importlib, importlib.util, pathlib, sys\n"
        "import pmt_lab\n"
        f"assert pathlib.Path(pmt_lab.__file__).is_relative_to({str(venv)!r}), pmt_lab.__file__\n"
        "for sub in ('drivers', 'protocols', 'simulators'):\n"
        "    mod = importlib.import_module('pmt_lab.' + sub)\n"
        f"    assert pathlib.Path(mod.__file__).is_relative_to({str(venv)!r})\n"
        "    assert importlib.util.find_spec(sub) is None, sub\n"
        "print('ok')\n"
    )
    result = subprocess.run(
        [str(python), "-c", probe], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    assert sorted(p.name for p in site.iterdir() if not p.name.endswith(".dist-info")) == [
        "pmt_lab"
    ]
    # The TUI's stylesheet is package data: without it the app cannot start.
    assert (site / "pmt_lab" / "tui" / "app.tcss").is_file()
    for name in ("drivers", "protocols", "simulators"):
        failed = subprocess.run(
            [str(python), "-c", f"import {name}"],
            cwd=elsewhere,
            env=env,
            capture_output=True,
            text=True,
        )
        assert failed.returncode != 0 and "ModuleNotFoundError" in failed.stderr
    helped = subprocess.run(
        [str(venv / "bin" / "pmt-lab"), "--help"],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
    )
    assert helped.returncode == 0, helped.stderr
    assert "usage: pmt-lab" in helped.stdout


@pytest.mark.parametrize("where", ["repo", "elsewhere"])
@pytest.mark.parametrize("how", ["module", "script"])
def test_help_runs_from_repo_root_and_elsewhere(where: str, how: str, tmp_path: Path) -> None:
    cwd = REPO if where == "repo" else tmp_path
    bindir = Path(sys.executable).parent
    cmd = (
        [sys.executable, "-m", "pmt_lab", "--help"]
        if how == "module"
        else [str(bindir / "pmt-lab"), "--help"]
    )
    result = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "usage: pmt-lab" in result.stdout
    for command in ("status", "config"):
        assert command in result.stdout
