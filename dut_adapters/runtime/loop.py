"""The DUT process: one loop around a :class:`~dut_adapters.runtime.node.DutNode` and the bus.

One thread: it sends the heartbeat on time, checks for a silent plant, waits on
the bus socket with a short ``select`` (or busy-polls, ``--poll``) and drains it
without blocking.  A receive thread would cost milliseconds of GIL hand-offs per
step (``docs/architecture.md``).  :func:`main` is the command line every
runtime-based DUT shares: runtime options from flags and ``HIL_*`` environment,
the firmware from a factory, the report at exit.

Exit codes: 0 the plant finished or safe-stopped, or SIGTERM/SIGINT; 2 configuration
error; 3 the plant was never heard or went silent; 4 internal error.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import sys
import time
from typing import Any, Callable, Sequence

from dut_adapters.runtime.firmware import Firmware
from dut_adapters.runtime.node import DutNode
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared import settings
from hil_shared.bus import ENV_CHANNEL, BusConfig, BusEndpoint
from hil_shared.errors import ConfigError, HilError
from hil_shared.protocol.codec import Protocol
from hil_shared.rundir import ENV_DUT_REPORT

EXIT_OK, EXIT_CONFIG, EXIT_PLANT_SILENT, EXIT_INTERNAL = 0, 2, 3, 4


def apply_realtime_measures(rt_priority: int) -> dict[str, Any]:
    """Freeze the start-up heap out of the garbage collector; SCHED_FIFO if asked.  Returns what was applied."""
    applied: dict[str, Any] = {}
    gc.collect()
    gc.freeze()  # start-up objects are never scanned again: shorter collections during the run
    applied["gc_freeze"] = True
    if rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            applied["sched_fifo"] = rt_priority
        except (AttributeError, OSError) as err:
            applied["sched_fifo"] = f"not applied: {err}"
    return applied


class DutProcess:
    """The bus, the node and the loop of one DUT run."""

    def __init__(self, firmware: Firmware, options: RuntimeOptions, bus_config: BusConfig,
                 protocol: Protocol | None = None, node_factory: Callable[..., DutNode] | None = None) -> None:
        self.options = options
        self.bus_config = bus_config
        self.protocol = protocol or Protocol(options.dbc)
        self.endpoint: BusEndpoint | None = None
        factory = node_factory or DutNode
        self.node = factory(firmware, options, self.protocol, self._send)
        self.exit_code = EXIT_OK
        self.realtime_measures: dict[str, Any] = {}

    def _send(self, msg) -> bool:
        ep = self.endpoint
        return ep.send(msg) if ep is not None else False

    def install_signal_handlers(self) -> None:
        def handler(signum, frame):  # noqa: ARG001
            self.node.request_stop("sigterm" if signum == signal.SIGTERM else "sigint")
        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def run(self) -> int:
        """Run until the plant finishes or stops, a signal, or plant silence; returns the exit code."""
        node = self.node
        try:
            self.endpoint = BusEndpoint(self.bus_config, "dut")
        except HilError as err:
            node.fault = {"code": node.FAULT["internal"], "name": "internal", "detail": f"bus: {err}"}
            node.request_stop("bus_error")
            self.exit_code = EXIT_CONFIG
            return self.exit_code
        self.realtime_measures = apply_realtime_measures(self.options.rt_priority)
        try:
            self._loop()
        except Exception as err:  # noqa: BLE001 - report what went wrong, exit non-zero
            node.fault = node.fault or {"code": node.FAULT["internal"], "name": "internal",
                                        "detail": f"{type(err).__name__}: {err}"}
            node.request_stop("internal_error")
            self.exit_code = EXIT_INTERNAL
        finally:
            self.endpoint.close()
        return self.exit_code

    def _loop(self) -> None:
        ep, node, opts = self.endpoint, self.node, self.options
        hb_period = opts.heartbeat_period_s
        wait = opts.select_timeout_s
        perf = time.perf_counter
        next_hb = perf()
        on_frame = node.on_frame
        busy = opts.poll
        while not node.stop_requested:
            now = perf()
            if now >= next_hb:
                node.heartbeat()
                next_hb += hb_period
                if next_hb < now:  # fell far behind (suspended?): do not burst
                    next_hb = now + hb_period
                silent = node.silent_for()
                if silent is not None:
                    self.exit_code = EXIT_PLANT_SILENT
                    node.request_stop(silent[0])
            # a blocking receive with a deadline: a frame wakes it, else the next heartbeat is due
            if busy or ep.wait_readable(min(wait, max(0.0, next_hb - perf()))):
                for msg in ep.poll():
                    on_frame(msg)
                    if node.stop_requested:
                        break
        node.heartbeat()  # one last heartbeat so the plant sees our final state

    def report(self) -> dict:
        ep = self.endpoint
        rep = self.node.report(self.exit_code, {"bus": self.bus_config.describe(),
                                                "realtime_measures": self.realtime_measures})
        if ep is not None:
            frames = rep["frames"]
            frames["own_echo"] += ep.own_echo
            frames["undecodable"] += ep.undecodable
            frames["send_errors"] = ep.send_errors
        return rep


def write_report(report: dict, path: str | None) -> None:
    """The report as one JSON line: to ``path`` (atomically, :func:`hil_shared.rundir.write_json`) or stdout."""
    from hil_shared.rundir import jsonable, write_json

    if path:
        write_json(path, report, indent=None)
    else:
        sys.stdout.write(json.dumps(jsonable(report), separators=(",", ":"), allow_nan=False) + "\n")
        sys.stdout.flush()


def main(prog: str, description: str, add_firmware_arguments: Callable[[argparse.ArgumentParser], None],
         make_firmware: Callable[[argparse.Namespace, RuntimeOptions], Firmware],
         argv: Sequence[str] | None = None, environ=None, make_node: Callable[..., DutNode] | None = None) -> int:
    """The command line of a runtime-based DUT: runtime flags + the firmware's own, then one run.

    ``make_node(args, firmware, options, protocol, send)`` replaces the protocol node (test doubles).
    """
    environ = os.environ if environ is None else environ
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_firmware_arguments(parser)
    settings.add_arguments(parser, RuntimeOptions, title="DUT runtime (also from HIL_* environment)")
    args = parser.parse_args(None if argv is None else list(argv))
    report_path = getattr(args, "report_file", None) or environ.get(ENV_DUT_REPORT) or None
    try:
        options = settings.load(RuntimeOptions, args=args, environ=environ, where="DUT options")
        report_path = options.report_file
        bus = BusConfig.from_env(environ)
        if bus.interface == "udp_multicast" and not bus.channel:
            raise ConfigError(f"environment {ENV_CHANNEL} is not set: on udp_multicast "
                              "the DUT must be told the plant's group (the harness sets it; see docs/dut.md)")
        firmware = make_firmware(args, options)
        factory = None
        if make_node is not None:
            def factory(fw, opts, proto, send):
                return make_node(args, fw, opts, proto, send)
        process = DutProcess(firmware, options, bus, node_factory=factory)
    except HilError as err:  # ConfigError, ProtocolError
        print(f"{prog}: configuration error: {err}", file=sys.stderr)
        from hil_shared.documents import DUT_REPORT_FORMAT

        write_report({"format": DUT_REPORT_FORMAT, "pid": os.getpid(), "exit_code": EXIT_CONFIG,
                      "exit_reason": "config_error", "error": str(err)}, report_path)
        return EXIT_CONFIG
    process.install_signal_handlers()
    code = process.run()
    write_report(process.report(), report_path)
    if code != EXIT_OK:
        detail = (process.node.fault or {}).get("detail") or process.node.exit_reason
        print(f"{prog}: exiting with {code}: {detail}", file=sys.stderr)
    return code
