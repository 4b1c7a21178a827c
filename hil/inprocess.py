"""One run in this process: the emulator's loop and a DUT (the runtime with a firmware) on python-can's virtual bus.

The same code as a real run -- the emulator session (:mod:`plant_emulator.session`),
the link and loop, the codec, the DUT runtime's node and loop -- without
processes or sockets: the DUT runs in a thread, the frames go through
python-can's in-memory ``virtual`` interface.  For fast tests of the protocol
logic and for anything that wants many runs cheaply.  It does not replace the
two-process runs (process lifecycle, real sockets, timing).
"""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

from dut_adapters.runtime.firmware import Firmware
from dut_adapters.runtime.loop import DutProcess
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared.bus import BusConfig
from hil_shared.documents import EmulatorSummary
from hil_shared.run_settings import RunSettings


@dataclass
class InProcessRun:
    """What :func:`run_inprocess` returns: the emulator's exit code and summary, the DUT's report."""

    exit_code: int
    summary: EmulatorSummary
    dut_report: dict
    dut_exit_code: int
    run_dir: Path | None


def run_inprocess(condition: str, firmware: Firmware | None, *, run_dir: str | Path | None = None,
                  runtime_options: RuntimeOptions | None = None, node_factory: Callable | None = None,
                  dut_timeout_s: float = 30.0, **settings: Any) -> InProcessRun:
    """Play ``condition`` against ``firmware`` in this process; ``settings`` are run settings by name.

    With ``run_dir`` the emulator writes its recording and ``emulator.json`` there
    (pass ``record=False`` for none).  ``firmware=None`` runs the emulator with no
    DUT on the bus (its start-up timeout then ends the run).
    """
    from plant_emulator.session import prepare, run, spec_from_settings

    bus = BusConfig(interface="virtual", channel=f"hil-inprocess-{secrets.token_hex(4)}")
    s = RunSettings(condition=condition, bus=bus, **settings)
    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    spec = spec_from_settings(s, run_dir, progress=False)
    prep = prepare(spec, s)
    dut = thread = None
    if firmware is not None:
        opts = replace(runtime_options or RuntimeOptions(), period_s=s.period_s)
        dut = DutProcess(firmware, opts, bus, node_factory=node_factory)
        thread = threading.Thread(target=dut.run, name="inprocess-dut", daemon=True)
        thread.start()
    try:
        code, summary = run(prep)
    finally:
        if thread is not None:
            thread.join(timeout=dut_timeout_s)
            if thread.is_alive():  # the plant never told it to stop: stop it
                dut.node.request_stop("harness_stop")
                thread.join(timeout=5.0)
    if run_dir is not None:
        from hil_shared.rundir import RunDir

        summary.write(RunDir(run_dir).emulator_summary)
    return InProcessRun(code, summary, dut.report() if dut is not None else {},
                        dut.exit_code if dut is not None else 0, Path(run_dir) if run_dir is not None else None)
