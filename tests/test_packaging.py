"""The package as a user installs it: a real (non-editable) install into a fresh venv, used from a
folder outside the checkout — shipped configs found by name, LICENSE and version in the metadata."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from helpers import ROOT


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    # the test environment's packages provide the dependencies (a path line in a .pth: its own .pth
    # files, among them the editable robotd's finder, are not run); only robotd itself is built and
    # installed, and the venv's own site-packages come first
    ask = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = subprocess.run([str(venv / "bin" / "python"), "-c", ask], capture_output=True, text=True, check=True,
                          timeout=60).stdout.strip()
    deps = {sysconfig.get_paths()[k] for k in ("purelib", "platlib")}
    (Path(site) / "_robotd_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    # build from a copy of the tracked files: an in-tree build would leave build/ in the checkout
    src = tmp_path_factory.mktemp("src")
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    r = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--no-deps", str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return venv


def run(venv: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "bin" / "robotd"), *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def test_installed_copy_is_not_the_checkout(installed, tmp_path):
    r = subprocess.run([str(installed / "bin" / "python"), "-c", "import robotd, robotd_adapters;"
                        "print(robotd.__file__); print(robotd_adapters.__file__)"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=60)
    files = r.stdout.split()
    assert len(files) == 2 and all(str(installed) in f for f in files), r.stdout + r.stderr


def test_shipped_configs_by_name_from_any_folder(installed, tmp_path):
    r = run(installed, tmp_path, "configs", "--json")
    assert r.returncode == 0, r.stderr
    names = {c["name"] for c in json.loads(r.stdout)}
    assert {p.stem for p in (ROOT / "configs").glob("*.yaml")} == names
    r = run(installed, tmp_path, "sim", "paper-s1", "--json", "--no-plot", "--out-dir", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["arrived"] is True
    r = run(installed, tmp_path, "configs", "lab-s3")
    assert r.stdout == (ROOT / "configs" / "lab-s3.yaml").read_text(encoding="utf-8")


def test_unknown_config_name_lists_the_shipped_ones(installed, tmp_path):
    r = run(installed, tmp_path, "sim", "paper-s9")
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "paper-s9" in lines[0] and "paper-s1" in lines[0] and "Traceback" not in r.stderr


def test_version_and_license_metadata(installed, tmp_path):
    r = run(installed, tmp_path, "--version")
    assert r.returncode == 0 and r.stdout.startswith("robotd ")
    dist = list(installed.glob("lib/python*/site-packages/robotd-*.dist-info"))
    assert len(dist) == 1
    assert "License-Expression: MIT" in (dist[0] / "METADATA").read_text()
    lic = list(dist[0].glob("licenses/LICENSE"))
    assert lic and "MIT License" in lic[0].read_text()
