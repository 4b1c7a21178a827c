"""hil_shared.lazy: a module imported at first use (how a PID DUT starts without scipy.signal)."""

import subprocess
import sys

import pytest

from hil_shared.lazy import lazy_module


def _python(code: str) -> None:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_lazy_module_runs_the_import_only_at_first_attribute_access():
    _python("import sys, types\n"
            "from hil_shared.lazy import lazy_module\n"
            "m = lazy_module('colorsys')\n"
            "assert 'colorsys' in sys.modules and type(m) is not types.ModuleType, 'executed too early'\n"
            "assert m.rgb_to_hsv(1.0, 0.0, 0.0) == (0.0, 1.0, 1.0)\n"
            "assert type(m) is types.ModuleType\n"
            "import colorsys\n"
            "assert colorsys is m and colorsys.hsv_to_rgb(0.0, 1.0, 1.0) == (1.0, 0.0, 0.0)\n")


def test_lazy_module_of_an_imported_module_is_that_module():
    import json

    assert lazy_module("json") is json


def test_lazy_module_names_a_module_that_does_not_exist():
    with pytest.raises(ImportError, match="no_such_module_here"):
        lazy_module("no_such_module_here")


def test_a_pid_reference_firmware_never_executes_scipy_signal():
    _python("import sys\n"
            "from dut_adapters.reference.firmware import ReferenceFirmware\n"
            "from dut_adapters.reference.options import ReferenceOptions\n"
            "ReferenceFirmware(ReferenceOptions(controller='pid'), 1e-3)\n"
            "loaded = [m for m in sys.modules if m.startswith('scipy.signal.')]\n"
            "assert not loaded, loaded[:5]\n")
