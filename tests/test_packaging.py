"""The wheel carries everything a run needs: package data (DBC, conditions, parameters, campaign file) and entry points.

Builds the project's wheel (``pip wheel --no-deps``), installs it into a plain directory, and
runs from outside the checkout with only that directory on the path (the dependencies come
from this environment).  An editable install would hide a file missing from the wheel.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA_FILES = ("hil_shared/protocol/pcds.dbc", "hil_shared/conditions.toml", "hil/campaign/paper.toml",
              "hil/campaign/paper_campaign.toml",
              "plant_emulator/model/default_params.toml", "plant_emulator/model/rigs.toml", "dut_adapters/reference/nominal_params.toml",
              "dut_adapters/c/kit/hil_dut.h", "dut_adapters/c/kit/hil_dut.c", "dut_adapters/c/kit/hil_bus.c",
              "dut_adapters/c/examples/pid_firmware.c")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                        str(out), str(ROOT)], capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        pytest.fail(f"pip wheel failed: {p.stderr[-2000:]}")
    (whl,) = out.glob("pcds_hil-*.whl")
    return whl


def test_the_wheel_carries_every_data_file_and_the_entry_points(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in DATA_FILES:
        assert f in names, f"{f} missing from {wheel.name}"
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    assert "hil = hil.__main__:_main" in text and "hil = hil.pytest_plugin" in text
    assert "[can.interface]" in text and "hil_udp = hil_shared.udp_interface:HilUdpMulticastBus" in text
    assert not any(n.startswith(("tests/", "test_campaigns/", "benchmarks/")) for n in names)


def test_the_reports_directory_is_installed_as_hil_reports_only(wheel):
    """A top-level ``reports`` in site-packages would collide with any other distribution's: none is installed."""
    names = set(zipfile.ZipFile(wheel).namelist())
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"hil", "hil_shared", "plant_emulator", "dut_adapters", "hil_reports"}
    sources = sorted(f.name for f in (ROOT / "reports").glob("*.py"))
    assert sorted(n.split("/")[1] for n in names if n.startswith("hil_reports/") and n.endswith(".py")) == sources


def test_the_wheel_holds_every_package_directory_of_the_tree(wheel):
    """pyproject.toml lists the packages by hand (the package-dir mapping rules out discovery): none is left out."""
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = []
    for top, installed in (("hil", "hil"), ("hil_shared", "hil_shared"), ("plant_emulator", "plant_emulator"),
                           ("dut_adapters", "dut_adapters"), ("reports", "hil_reports")):
        for init in (ROOT / top).rglob("__init__.py"):
            inside = init.relative_to(ROOT / top).as_posix()
            if f"{installed}/{inside}" not in names:
                missing.append(f"{top}/{inside}")
    assert missing == []


def test_an_installed_wheel_finds_its_data_outside_the_checkout(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, timeout=600)
    code = ("import hil, sys; from hil.campaign import load_campaign_data; "
            "from hil_shared.conditions import builtin_conditions; from plant_emulator.model.params import load_plant_params; "
            "from dut_adapters.reference.nominal import load_nominal_params; from hil_shared.protocol.codec import Protocol; "
            "d = load_campaign_data(); assert str(d.path).startswith(sys.argv[1]), d.path; "
            "assert str(d.campaign_path).startswith(sys.argv[1]), d.campaign_path; "
            "assert len(d.cells) >= 10 and len(builtin_conditions()) >= 6; load_plant_params(); load_nominal_params(); "
            "Protocol(); import hil_reports; assert hil_reports.__file__.startswith(sys.argv[1]); "
            "import importlib.util; assert importlib.util.find_spec('reports') is None; print('ok', hil.__file__)")
    # the wheel's directory first on the path, run from outside the checkout: the editable install is shadowed
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    p = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(target)!r}); {code}",
                        str(target)], capture_output=True, text=True, cwd=tmp_path, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.startswith("ok") and str(target) in p.stdout
