"""DUT adapter lifecycle: real child processes, no mocks."""

import json
import os
import signal
import sys
from pathlib import Path

import pytest

from dut_adapters.launch.base import DutAdapter
from dut_adapters.launch.external import ExternalAdapter
from dut_adapters.launch.process import ProcessAdapter
from dut_adapters.launch.registry import adapter_names, get_adapter_class, make_adapter
from hil_shared.bus import BusConfig
from hil_shared.errors import ConfigError, DutError

PY = sys.executable
IGNORES_SIGTERM = [PY, "-c", "import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                   "print('ignoring SIGTERM', flush=True)\ntime.sleep(120)"]
SLEEPS = [PY, "-c", "import time; print('up', flush=True); time.sleep(120)"]


@pytest.fixture
def bus():
    return BusConfig().resolved()


def _wait_for_line(path: Path, adapter: DutAdapter, timeout_s: float = 20.0) -> None:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return
        assert adapter.poll() is None, "child ended early"
        time.sleep(0.02)
    raise AssertionError(f"{path} stayed empty")


def test_process_gets_the_bus_and_run_through_env_and_captures_output(tmp_path, bus):
    code = ("import json, os, sys\n"
            "print(json.dumps({k: v for k, v in os.environ.items() if k.startswith('HIL_')}))\n"
            "print('to stderr', file=sys.stderr)\n")
    a = ProcessAdapter([PY, "-c", code], period_s=0.002)
    a.start(bus, tmp_path)
    assert a.wait(30) == 0
    env = json.loads((tmp_path / "dut.stdout").read_text())
    assert env["HIL_CAN_INTERFACE"] == "udp_multicast"
    assert env["HIL_CAN_CHANNEL"] == bus.channel
    assert env["HIL_CAN_PORT"] == str(bus.port)
    assert env["HIL_CAN_BITRATE"] == "1000000"
    assert env["HIL_PERIOD_S"] == "0.002"
    assert env["HIL_RUN_DIR"] == str(tmp_path)
    assert env["HIL_DUT_REPORT"] == str(tmp_path / "dut_report.json")
    assert Path(env["HIL_DBC"]).name == "pcds.dbc" and Path(env["HIL_DBC"]).exists()
    assert (tmp_path / "dut.stderr").read_text().strip() == "to stderr"
    info = a.info()
    assert info["exit_code"] == 0 and info["signal"] is None and info["pid"] != os.getpid()
    assert info["argv"][0] == PY and info["stopped_by_harness"] is False


def test_argv_runs_without_a_shell(tmp_path, bus):
    a = ProcessAdapter([PY, "-c", "import sys; print(sys.argv[1:])", "$HOME; echo hacked", "*"])
    a.start(bus, tmp_path)
    assert a.wait(30) == 0
    assert (tmp_path / "dut.stdout").read_text().strip() == "['$HOME; echo hacked', '*']"


def test_stop_sends_sigterm_and_is_safe_twice(tmp_path, bus):
    a = ProcessAdapter(SLEEPS)
    a.start(bus, tmp_path)
    _wait_for_line(tmp_path / "dut.stdout", a)
    assert a.running
    assert a.stop(timeout_s=10) == -signal.SIGTERM
    assert a.stop(timeout_s=10) == -signal.SIGTERM
    info = a.info()
    assert info["signal"] == signal.SIGTERM and info["exit_code"] is None and info["stopped_by_harness"]
    assert not a.running


def test_stop_kills_a_program_that_ignores_sigterm_after_the_timeout(tmp_path, bus):
    a = ProcessAdapter(IGNORES_SIGTERM)
    a.start(bus, tmp_path)
    _wait_for_line(tmp_path / "dut.stdout", a)
    assert a.stop(timeout_s=0.3) == -signal.SIGKILL
    assert a.info()["signal"] == signal.SIGKILL


def test_context_manager_stops_the_process(tmp_path, bus):
    with ProcessAdapter(SLEEPS) as a:
        a.start(bus, tmp_path)
        _wait_for_line(tmp_path / "dut.stdout", a)
    assert a.poll() == -signal.SIGTERM


def test_stop_before_start_and_poll_before_start_are_harmless():
    a = ProcessAdapter(SLEEPS)
    assert a.poll() is None
    assert a.stop() is None


def test_missing_executable_is_a_dut_error_naming_it(tmp_path, bus):
    a = ProcessAdapter(["/nonexistent/firmware.elf", "--x"])
    with pytest.raises(DutError, match="firmware.elf"):
        a.start(bus, tmp_path)
    assert a.stop() == 127


@pytest.mark.parametrize("argv", ["python -c pass", [], [1, 2]])
def test_argv_must_be_a_list_of_strings(argv):
    with pytest.raises(DutError, match="argv"):
        ProcessAdapter(argv)


def test_start_twice_is_an_error(tmp_path, bus):
    a = ProcessAdapter([PY, "-c", "pass"])
    a.start(bus, tmp_path)
    try:
        with pytest.raises(DutError, match="twice"):
            a.start(bus, tmp_path)
    finally:
        a.stop()


def test_external_adapter_never_ends_and_stop_returns_at_once(tmp_path, bus):
    a = ExternalAdapter("ECU rev B on can0")
    a.start(bus, tmp_path)
    assert a.poll() is None and a.wait(0.0) is None
    assert a.stop() is None and a.stop() is None
    info = a.info()
    assert info["adapter"] == "external" and info["description"] == "ECU rev B on can0" and info["pid"] is None


def test_registry_knows_the_builtin_adapters_by_name():
    assert adapter_names()[:2] == ("process", "external")
    assert get_adapter_class("process") is ProcessAdapter
    assert isinstance(make_adapter("external", "bench"), ExternalAdapter)
    with pytest.raises(ConfigError, match="unknown DUT adapter 'jtag'.*process, external"):
        get_adapter_class("jtag")
