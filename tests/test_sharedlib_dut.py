"""Firmware as a shared library (dut_adapters/launch/sharedlib.py): the C ABI, the ctypes host, the adapter, a full run.

The ABI structures are compiled from hil_dut.h and compared with the ctypes mirror; a
probe library built here records what the host hands it; the example PID built as
``libpid_firmware.so`` runs table1-1 through ``hil run`` and must agree with the
Python reference PID within 1 %.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from c_kit_support import c_build, run_against_reference_pid  # noqa: E402

from dut_adapters.c import KIT_DIR, CompilerNotFound, find_compiler  # noqa: E402
from dut_adapters.launch.registry import adapter_names, get_adapter_class, make_adapter  # noqa: E402
from dut_adapters.runtime.firmware import WireInputs  # noqa: E402
from dut_adapters.runtime.node import DutNode  # noqa: E402
from dut_adapters.runtime.options import RuntimeOptions  # noqa: E402
from dut_adapters.launch.sharedlib import (  # noqa: E402
    ABI_STRUCTS,
    FirmwareStepError,
    FwInputs,
    FwSensors,
    SensorSharedLibraryFirmware,
    SharedLibraryAdapter,
    SharedLibraryFirmware,
    load_firmware,
    sharedlib_argv,
)
from hil_shared.bus import BusConfig  # noqa: E402
from hil_shared.errors import ConfigError, DutError  # noqa: E402
from hil_shared.protocol.codec import DEFAULT_DBC, Protocol  # noqa: E402

PROTO = Protocol()

PROBE_SOURCE = r"""
#include <string.h>
#include "hil_dut.h"

static fw_config config;
static char first_arg[64], run_dir[256];
static fw_inputs last_inputs;
static fw_sensors last_sensors;
static int n_init, n_step, n_sensors;

int fw_init(const fw_config *c)
{
    config = *c;
    n_init++;
    first_arg[0] = run_dir[0] = '\0';
    if (c->argc > 1) strncpy(first_arg, c->argv[1], sizeof first_arg - 1);
    if (c->run_dir) strncpy(run_dir, c->run_dir, sizeof run_dir - 1);
    return c->argc > 1 && !strcmp(c->argv[1], "fail") ? 7 : 0;
}

int fw_step(const fw_inputs *in, fw_outputs *out)
{
    last_inputs = *in;
    n_step++;
    if (in->step == 5) return 3;
    out->drive_V = in->force_ref_N / 1000.0;
    out->valve1_V = in->p1_mV / 1000.0;
    out->valve2_V = -in->motor_speed_rpm / 100.0;
    return 0;
}

void fw_on_sensors(const fw_sensors *s) { last_sensors = *s; n_sensors++; }
const char *fw_name(void) { return "probe"; }
const char *fw_version(void) { return "probe-3.2"; }

const fw_inputs *probe_inputs(void) { return &last_inputs; }
const fw_sensors *probe_sensors(void) { return &last_sensors; }
const char *probe_first_arg(void) { return first_arg; }
const char *probe_run_dir(void) { return run_dir; }
double probe_period(void) { return config.period_s; }
unsigned probe_abi(void) { return config.abi_version; }
int probe_count(int which) { return which == 0 ? n_init : which == 1 ? n_step : n_sensors; }
"""


def _compiler():
    try:
        return find_compiler()
    except CompilerNotFound as err:
        pytest.skip(f"the C kit cannot be built here: {err}")


def _shared_library(tmp_path: Path, source: str, name: str) -> Path:
    """``source`` compiled alone as ``lib<name>.so`` against the kit's header."""
    cc = _compiler()
    src, lib = tmp_path / f"{name}.c", tmp_path / f"lib{name}.so"
    src.write_text(source)
    subprocess.run([*shlex.split(cc), "-std=c11", "-Wall", "-Werror", "-fPIC", "-shared", "-I", str(KIT_DIR),
                    str(src), "-o", str(lib)], check=True, capture_output=True, text=True)
    return lib


@pytest.fixture(scope="module")
def kit(pytestconfig):
    return c_build(pytestconfig)


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    return _shared_library(tmp_path_factory.mktemp("probe"), PROBE_SOURCE, "probe")


def test_abi_structs_match_the_header_field_by_field(tmp_path):
    cc = _compiler()
    lines = ['#include <stdio.h>', '#include <stddef.h>', '#include "hil_dut.h"', "int main(void) {", 'printf("{");']
    for i, (cname, cls) in enumerate(ABI_STRUCTS.items()):
        lines.append(f'printf("%s\\"{cname}\\": {{\\"size\\": %zu", "{"," if i else ""}", sizeof({cname}));')
        for field, _ in cls._fields_:
            lines.append(f'printf(", \\"{field}\\": %zu", offsetof({cname}, {field}));')
        lines.append('printf("}");')
    lines += ['printf("}\\n");', "return 0; }"]
    src, exe = tmp_path / "layout.c", tmp_path / "layout"
    src.write_text("\n".join(lines))
    subprocess.run([*shlex.split(cc), "-std=c11", "-I", str(KIT_DIR), str(src), "-o", str(exe)], check=True)
    layout = json.loads(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
    for cname, cls in ABI_STRUCTS.items():
        assert layout[cname]["size"] == ctypes.sizeof(cls), cname
        for field, _ in cls._fields_:
            assert layout[cname][field] == getattr(cls, field).offset, f"{cname}.{field}"


def test_sharedlib_adapter_is_registered_and_starts_the_host_without_a_shell(kit):
    assert "sharedlib" in adapter_names() and get_adapter_class("sharedlib") is SharedLibraryAdapter
    adapter = make_adapter("sharedlib", kit.shared_library, fw_args=["--gain=2"], runtime_options=RuntimeOptions(poll=True))
    assert adapter.kind == "sharedlib"
    assert adapter.argv == [sys.executable, "-m", "dut_adapters.launch.sharedlib", "--poll", "--fw-arg=--gain=2",
                            "--library", str(kit.shared_library.resolve())]
    assert adapter.info()["library"] == str(kit.shared_library.resolve())
    with pytest.raises(DutError, match="does not exist"):
        SharedLibraryAdapter(kit.shared_library.with_name("libnothing.so"))


def test_host_hands_the_firmware_its_config_inputs_and_sensor_frames(probe, tmp_path):
    fw = load_firmware(probe, ["--gain"], run_dir=str(tmp_path))
    assert isinstance(fw, SensorSharedLibraryFirmware) and fw.name == "probe" and fw.version == "probe-3.2"
    lib = fw._lib
    lib.probe_inputs.restype = ctypes.POINTER(FwInputs)
    lib.probe_sensors.restype = ctypes.POINTER(FwSensors)
    lib.probe_first_arg.restype = lib.probe_run_dir.restype = ctypes.c_char_p
    lib.probe_period.restype = ctypes.c_double
    sent = []
    node = DutNode(fw, RuntimeOptions(period_s=0.002), PROTO, lambda msg: sent.append(PROTO.decode(msg)) or True)
    assert lib.probe_count(0) == 1 and lib.probe_period() == 0.002 and lib.probe_abi() == 1
    assert lib.probe_first_arg() == b"--gain" and lib.probe_run_dir() == os.fsencode(tmp_path)
    node.on_frame(PROTO.can_message("PlantStatus", {"State": 1, "Reason": 0, "Step": 0}, 0))
    for n in range(8):
        node.on_frame(PROTO.can_message("PlantAnalog", {"P1Voltage": 1000 + n, "P2Voltage": 300, "TankVoltage": 5000}, n))
        s = lib.probe_sensors().contents
        assert (s.which, s.counter, s.p1_mV, s.p2_mV, s.tank_mV) == (1, n, 1000 + n, 300, 5000)
        assert n or math.isnan(s.xL_mV)  # no PlantMotion yet before step 0's
        node.on_frame(PROTO.can_message("PlantMotion", {"LoadPosVoltage": 5100, "MotorSpeed": -12.5, "Step": n}, n))
        assert (lib.probe_sensors().contents.which, lib.probe_sensors().contents.motor_speed_rpm) == (2, -12.5)
        node.on_frame(PROTO.can_message("ForceSetpoint", {"ForceRef": 250.0 * n, "Step": n}, n))
        i = lib.probe_inputs().contents
        if n <= 5:
            assert (i.step, i.t_s, i.force_ref_N, i.p1_mV, i.xL_mV, i.motor_speed_rpm, i.fresh) == \
                   (n, n * 0.002, 250.0 * n, 1000 + n, 5100, -12.5, 1)
    assert lib.probe_count(2) == 16
    commands = [d.signals for d in sent if d.name == "DutCommand"]
    assert [c["StepEcho"] for c in commands] == list(range(8))
    assert (commands[2]["DriveCmd"], commands[2]["Valve1Cmd"], commands[2]["Valve2Cmd"]) == (500, 1002, 124)
    # fw_step returned 3 at step 5: fault internal, zero commands from then on, the firmware is not called again
    assert node.fault["name"] == "internal" and "fw_step returned 3" in node.fault["detail"] and node.fault["step"] == 5
    assert all((c["DriveCmd"], c["Valve1Cmd"], c["Valve2Cmd"]) == (0, 0, 0) for c in commands[5:])
    assert lib.probe_count(1) == 6
    assert node.report(0)["version"] == "probe-3.2"  # fw_version(), into dut_report.json
    assert node.report(0)["firmware"] == {"name": "probe", "library": str(probe.resolve()), "abi_version": 1,
                                          "on_sensors": True}


def test_host_refuses_a_library_that_fails_to_init_or_lacks_the_abi(probe, kit, tmp_path):
    failing = load_firmware(probe, ["fail"])
    with pytest.raises(ConfigError, match="fw_init returned 7"):
        failing.start(0.001)
    with pytest.raises(FirmwareStepError):
        failing.step(WireInputs(5, 0.005, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0))
    half = _shared_library(tmp_path, '#include "hil_dut.h"\nint fw_init(const fw_config *c) { (void)c; return 0; }\n',
                           "half")
    with pytest.raises(ConfigError, match="exports no fw_step"):
        load_firmware(half)
    with pytest.raises(ConfigError, match="cannot be loaded"):
        load_firmware(tmp_path / "half.c")
    # the example PID has no fw_on_sensors: the runtime never calls the sensor hook for it
    assert type(load_firmware(kit.shared_library)) is SharedLibraryFirmware


def test_host_process_reports_a_missing_library_as_a_configuration_error(tmp_path):
    report = tmp_path / "dut_report.json"
    env = {**os.environ, **BusConfig().resolved().to_env(), "HIL_DUT_REPORT": str(report), "HIL_DBC": str(DEFAULT_DBC)}
    proc = subprocess.run(sharedlib_argv(tmp_path / "libgone.so"), env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "libgone.so" in proc.stderr
    rep = json.loads(report.read_text())
    assert rep["exit_reason"] == "config_error" and "libgone.so" in rep["error"]


def test_sharedlib_pid_matches_the_python_reference_pid_on_table1_1_lockstep(kit, tmp_path, tmp_path_factory):
    adapter = SharedLibraryAdapter(kit.shared_library, runtime_options=RuntimeOptions(poll=True))
    result, report = run_against_reference_pid(tmp_path, tmp_path_factory, "PID .so in the host", *adapter.argv)
    assert report["name"] == "c-pid" and report["firmware"]["library"] == str(kit.shared_library.resolve())
    assert report["steps"]["answered"] == 7000 and report["exit_reason"] == "plant_finished"
    assert report["pid"] == result["dut"]["pid"] != os.getpid()  # the firmware ran in the host process


def test_hil_run_takes_a_firmware_library_directly(kit, tmp_path):
    from hil.cli import main

    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--duration", "1.5", "--dut-lib", str(kit.shared_library),
                 "--out", str(out), "-q"])
    (run_dir,) = out.iterdir()
    res = json.loads((run_dir / "result.json").read_text())
    assert code == 0 and res["outcome"] == "pass", res["reason"]
    assert res["dut"]["adapter"] == "sharedlib" and res["dut"]["report"]["name"] == "c-pid"
    assert run_dir.name.startswith("table1-1-pid_firmware-")


#: the example PID with a sign on its pump drive taken from its own arguments (``--sign 1`` or ``--sign -1``),
#: writing the argv it got to RUN_DIR/dut/fw_argv.txt; any other argument is refused by fw_init
SIGNED_PID_WRAPPER = r"""
#undef fw_init
#undef fw_step
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static double drive_sign = 1.0;

int fw_init(const fw_config *cfg)
{
    if (cfg->run_dir) {
        char path[4096];
        snprintf(path, sizeof path, "%s/fw_argv.txt", cfg->run_dir);
        FILE *f = fopen(path, "w");
        if (!f) return 5;
        for (int i = 0; i < cfg->argc; i++) fprintf(f, "%s\n", cfg->argv[i]);
        fclose(f);
    }
    if (cfg->argv[cfg->argc] != NULL) return 6;
    for (int i = 1; i < cfg->argc; i++) {
        if (!strcmp(cfg->argv[i], "--sign") && i + 1 < cfg->argc) drive_sign = atof(cfg->argv[++i]);
        else { fprintf(stderr, "signed_pid: unknown argument %s\n", cfg->argv[i]); return 2; }
    }
    return pid_fw_init(cfg);
}

int fw_step(const fw_inputs *in, fw_outputs *out)
{
    int rc = pid_fw_step(in, out);
    out->drive_V *= drive_sign;
    return rc;
}
"""


@pytest.fixture(scope="module")
def signed_pid(pytestconfig, tmp_path_factory):
    """``libsigned_pid.so``: the example PID source renamed and wrapped by :data:`SIGNED_PID_WRAPPER`."""
    from dut_adapters.c import EXAMPLE_PID

    src = tmp_path_factory.mktemp("signed-pid") / "signed_pid.c"
    src.write_text("#define fw_init pid_fw_init\n#define fw_step pid_fw_step\n" + Path(EXAMPLE_PID).read_text()
                   + SIGNED_PID_WRAPPER)
    return c_build(pytestconfig, firmware=[str(src)], name="signed_pid").shared_library


def test_hil_run_and_rerun_hand_the_arguments_after_dashdash_to_the_dut_lib_firmware(signed_pid, tmp_path):
    from hil.cli import main

    lib = str(signed_pid.resolve())
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--duration", "1.5", "--dut-lib", str(signed_pid),
                 "--out", str(out), "-q", "--", "--sign", "1"])
    (run_dir,) = out.iterdir()
    res = json.loads((run_dir / "result.json").read_text())
    assert code == 0 and res["outcome"] == "pass", res["reason"]
    assert (run_dir / "dut" / "fw_argv.txt").read_text().splitlines() == [lib, "--sign", "1"]
    assert json.loads((run_dir / "run_spec.json").read_text())["dut"]["dut_lib_args"] == ["--sign", "1"]
    # hil rerun appends what follows its -- to the recorded library's arguments: the drive negated, caught
    code = main(["rerun", str(run_dir), "--out", str(tmp_path / "rerun"), "-q", "--", "--sign", "-1"])
    (again,) = (tmp_path / "rerun").iterdir()
    res = json.loads((again / "result.json").read_text())
    assert (again / "dut" / "fw_argv.txt").read_text().splitlines() == [lib, "--sign", "1", "--sign", "-1"]
    assert code == 1 and res["outcome"] == "fail" and res["reason_code"] == "rig_trip", res["reason"]


def test_dut_lib_arguments_need_a_library_and_one_the_firmware_refuses_ends_the_run_with_its_words(signed_pid,
                                                                                                     tmp_path):
    from hil.cli import main
    from hil.spec import DutChoice

    with pytest.raises(ConfigError, match="dut_lib_args .* no dut_lib"):
        DutChoice(dut_lib_args=("--sign", "-1"))
    assert DutChoice(dut_lib=str(signed_pid), dut_lib_args=("--sign", "-1")).lib_text() == \
        f"{signed_pid} -- --sign -1"
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--duration", "1.5", "--dut-lib", str(signed_pid),
                 "--out", str(out), "-q", "--", "--gain", "2"])
    (run_dir,) = out.iterdir()
    res = json.loads((run_dir / "result.json").read_text())
    assert code == 3 and res["outcome"] == "error" and res["reason_code"] == "dut_exited"
    assert "signed_pid: unknown argument --gain" in res["reason"] and "fw_init returned 2" in res["reason"]


def test_c_kit_page_documents_every_fw_config_field():
    doc = (Path(__file__).resolve().parent.parent / "docs" / "c_dut_kit.md").read_text()
    section = doc.split("### What `fw_init` gets: `fw_config`", 1)[1].split("\n### ", 1)[0]
    first_cells = [line.split("|")[1] for line in section.splitlines() if line.startswith("| `")]
    documented = {name.strip(" `") for cell in first_cells for name in cell.split(",")}
    assert documented == {name for name, _ in ABI_STRUCTS["fw_config"]._fields_}
