"""Firmware built as a shared library, hosted by the Python DUT runtime in a process of its own.

A firmware team builds its control code as ``libfw.so`` exporting the C ABI of
``dut_adapters/c/kit/hil_dut.h`` (version 1)::

    int  fw_init(const fw_config *config);               /* required */
    int  fw_step(const fw_inputs *in, fw_outputs *out);  /* required */
    void fw_on_sensors(const fw_sensors *sensors);       /* optional */
    const char *fw_name(void);                           /* optional */
    const char *fw_version(void);                        /* optional */

and runs it with ``python -m dut_adapters.launch.sharedlib --library libfw.so [runtime options]``:
:class:`SharedLibraryFirmware` loads it with :mod:`ctypes` and plugs it into the DUT
runtime (:mod:`dut_adapters.runtime`), which speaks the protocol on the bus.  The
firmware therefore runs in the host process, never inside the harness or the emulator.
:class:`SharedLibraryAdapter` (registry name ``sharedlib``) is the
:class:`~dut_adapters.launch.process.ProcessAdapter` that starts that host.

The ctypes structures below mirror the header field by field;
``tests/test_sharedlib_dut.py`` compiles the header and checks every offset and size.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from pathlib import Path
from typing import Sequence

from dut_adapters.launch.process import ProcessAdapter
from dut_adapters.runtime.firmware import Firmware, WireInputs
from hil_shared.errors import ConfigError, DutError
from hil_shared.rundir import ENV_RUN_DIR

ABI_VERSION = 1
FW_SENSORS_ANALOG, FW_SENSORS_MOTION = 1, 2


class FwConfig(ctypes.Structure):
    _fields_ = [("abi_version", ctypes.c_uint32), ("reserved0", ctypes.c_uint32), ("period_s", ctypes.c_double),
                ("run_dir", ctypes.c_char_p), ("argc", ctypes.c_int32), ("reserved1", ctypes.c_int32),
                ("argv", ctypes.POINTER(ctypes.c_char_p))]


class FwInputs(ctypes.Structure):
    _fields_ = [("step", ctypes.c_uint64), ("t_s", ctypes.c_double), ("force_ref_N", ctypes.c_double),
                ("p1_mV", ctypes.c_double), ("p2_mV", ctypes.c_double), ("tank_mV", ctypes.c_double),
                ("xL_mV", ctypes.c_double), ("motor_speed_rpm", ctypes.c_double), ("fresh", ctypes.c_int32),
                ("reserved0", ctypes.c_int32)]


class FwOutputs(ctypes.Structure):
    _fields_ = [("drive_V", ctypes.c_double), ("valve1_V", ctypes.c_double), ("valve2_V", ctypes.c_double)]


class FwSensors(ctypes.Structure):
    _fields_ = [("which", ctypes.c_uint32), ("counter", ctypes.c_uint32), ("p1_mV", ctypes.c_double),
                ("p2_mV", ctypes.c_double), ("tank_mV", ctypes.c_double), ("xL_mV", ctypes.c_double),
                ("motor_speed_rpm", ctypes.c_double)]


#: the ABI's structures by their C names (for the layout test)
ABI_STRUCTS = {"fw_config": FwConfig, "fw_inputs": FwInputs, "fw_outputs": FwOutputs, "fw_sensors": FwSensors}


class FirmwareStepError(DutError):
    """``fw_step`` or ``fw_on_sensors`` reported a failure (the runtime turns it into fault ``internal``)."""


def open_library(path: Path) -> ctypes.CDLL:
    """``dlopen`` the firmware; ConfigError naming the file when it cannot be loaded."""
    if not path.is_file():
        raise ConfigError(f"shared library {path}: no such file")
    try:
        return ctypes.CDLL(str(path))
    except OSError as err:
        raise ConfigError(f"shared library {path}: cannot be loaded: {err}") from err


def _symbol(lib: ctypes.CDLL, name: str, path: Path, required: bool):
    try:
        return getattr(lib, name)
    except AttributeError:
        if required:
            raise ConfigError(f"shared library {path}: exports no {name}() (the firmware ABI of "
                              "dut_adapters/c/kit/hil_dut.h needs fw_init and fw_step)") from None
        return None


class SharedLibraryFirmware(Firmware):
    """A firmware ``.so`` behind the :class:`~dut_adapters.runtime.firmware.Firmware` interface."""

    def __init__(self, library: str | os.PathLike, fw_args: Sequence[str] = (), run_dir: str | None = None, *,
                 lib: ctypes.CDLL | None = None) -> None:
        self.path = Path(library).resolve()
        self._lib = lib if lib is not None else open_library(self.path)
        self._init = _symbol(self._lib, "fw_init", self.path, True)
        self._init.argtypes, self._init.restype = [ctypes.POINTER(FwConfig)], ctypes.c_int
        self._step = _symbol(self._lib, "fw_step", self.path, True)
        self._step.argtypes, self._step.restype = [ctypes.POINTER(FwInputs), ctypes.POINTER(FwOutputs)], ctypes.c_int
        self._sensors_fn = _symbol(self._lib, "fw_on_sensors", self.path, False)
        if self._sensors_fn is not None:
            self._sensors_fn.argtypes, self._sensors_fn.restype = [ctypes.POINTER(FwSensors)], None
        name_fn = _symbol(self._lib, "fw_name", self.path, False)
        fw_name = None
        if name_fn is not None:
            name_fn.argtypes, name_fn.restype = [], ctypes.c_char_p
            raw = name_fn()
            fw_name = raw.decode("utf-8", "replace") if raw else None
        self.name = fw_name or self.path.stem
        self.version = self._text_symbol("fw_version")
        self.fw_args = [str(a) for a in fw_args]
        self.run_dir = run_dir
        self._in, self._out, self._sensors = FwInputs(), FwOutputs(), FwSensors()
        for key in ("p1_mV", "p2_mV", "tank_mV", "xL_mV", "motor_speed_rpm"):
            setattr(self._sensors, key, math.nan)
        self._in_ref, self._out_ref = ctypes.byref(self._in), ctypes.byref(self._out)
        self._sensors_ref = ctypes.byref(self._sensors)
        self._keep: list = []  # buffers fw_config points into, alive as long as the firmware

    def _text_symbol(self, name: str, max_chars: int = 200) -> str | None:
        """The text an optional ``const char *name(void)`` returns (bounded; None when absent or NULL)."""
        fn = _symbol(self._lib, name, self.path, False)
        if fn is None:
            return None
        fn.argtypes, fn.restype = [], ctypes.c_char_p
        raw = fn()
        return raw[:max_chars].decode("utf-8", "replace") if raw else None

    def start(self, period_s: float) -> None:
        argv = [os.fsencode(a) for a in [str(self.path), *self.fw_args]]
        c_argv = (ctypes.c_char_p * (len(argv) + 1))(*argv, None)
        run_dir = os.fsencode(self.run_dir) if self.run_dir else None
        config = FwConfig(abi_version=ABI_VERSION, period_s=float(period_s), run_dir=run_dir, argc=len(argv),
                          argv=c_argv)
        self._keep = [argv, c_argv, run_dir, config]
        rc = self._init(ctypes.byref(config))
        if rc != 0:
            raise ConfigError(f"shared library {self.path}: fw_init returned {rc}")

    def step(self, inputs: WireInputs) -> tuple[float, float, float]:
        i = self._in
        i.step, i.t_s, i.force_ref_N = inputs.step, inputs.t_s, inputs.force_ref_N
        i.p1_mV, i.p2_mV, i.tank_mV, i.xL_mV = inputs.p1_mV, inputs.p2_mV, inputs.tank_mV, inputs.xL_mV
        i.motor_speed_rpm, i.fresh = inputs.motor_speed_rpm, 1 if inputs.fresh else 0
        rc = self._step(self._in_ref, self._out_ref)
        if rc != 0:
            raise FirmwareStepError(f"fw_step returned {rc}")
        o = self._out
        return o.drive_V, o.valve1_V, o.valve2_V

    def describe(self) -> dict:
        return {"name": self.name, "library": str(self.path), "abi_version": ABI_VERSION,
                "on_sensors": self._sensors_fn is not None}


class SensorSharedLibraryFirmware(SharedLibraryFirmware):
    """The same, for a library that exports ``fw_on_sensors`` (the runtime calls the hook only when overridden)."""

    def on_sensors(self, message: str, signals: dict, counter: int) -> None:
        s = self._sensors
        if message == "PlantAnalog":
            s.which, s.p1_mV, s.p2_mV, s.tank_mV = (FW_SENSORS_ANALOG, signals["P1Voltage"], signals["P2Voltage"],
                                                    signals["TankVoltage"])
        else:
            s.which, s.xL_mV, s.motor_speed_rpm = FW_SENSORS_MOTION, signals["LoadPosVoltage"], signals["MotorSpeed"]
        s.counter = counter
        self._sensors_fn(self._sensors_ref)


def load_firmware(library: str | os.PathLike, fw_args: Sequence[str] = (), run_dir: str | None = None) -> SharedLibraryFirmware:
    """The firmware in ``library``, with the sensor hook when it exports ``fw_on_sensors``."""
    path = Path(library).resolve()
    lib = open_library(path)
    cls = SensorSharedLibraryFirmware if hasattr(lib, "fw_on_sensors") else SharedLibraryFirmware
    return cls(path, fw_args, run_dir, lib=lib)


# ---------------------------------------------------------------------------
# the host process and its adapter

PROG = "python -m dut_adapters.launch.sharedlib"


def sharedlib_argv(library: str | os.PathLike, fw_args: Sequence[str] = (), runtime_options=None,
                   python: str | None = None) -> list[str]:
    """The argv that hosts ``library``: ``python -m dut_adapters.launch.sharedlib --library ...`` (runtime flags added)."""
    from hil_shared import settings

    argv = [python or sys.executable, "-m", "dut_adapters.launch.sharedlib"]
    if runtime_options is not None:
        argv += settings.to_argv(runtime_options)
    argv += [f"--fw-arg={a}" for a in fw_args]
    return argv + ["--library", str(Path(library).resolve())]  # last: the harness labels a run by it


class SharedLibraryAdapter(ProcessAdapter):
    """A firmware ``.so`` as the DUT: the shared-library host started as a process (no shell)."""

    kind = "sharedlib"

    def __init__(self, library: str | os.PathLike, *, fw_args: Sequence[str] = (), runtime_options=None,
                 python: str | None = None, period_s: float = 1e-3, dbc_path: str | Path | None = None,
                 cwd: str | Path | None = None) -> None:
        self.library = Path(library).resolve()
        if not self.library.is_file():
            raise DutError(f"SharedLibraryAdapter: library {self.library} does not exist")
        super().__init__(sharedlib_argv(self.library, fw_args, runtime_options, python), period_s=period_s,
                         dbc_path=dbc_path, cwd=cwd)

    def _info(self) -> dict:
        return {**super()._info(), "library": str(self.library)}


def _add_arguments(parser) -> None:
    group = parser.add_argument_group("shared-library firmware")
    group.add_argument("--library", required=True, metavar="PATH",
                       help="the firmware .so (exports fw_init and fw_step, dut_adapters/c/kit/hil_dut.h)")
    group.add_argument("--fw-arg", action="append", default=[], metavar="ARG",
                       help="an argument for the firmware's fw_config.argv (repeatable; --fw-arg=-x for dashes)")


def _make_firmware(args, runtime_options) -> Firmware:
    return load_firmware(args.library, args.fw_arg, os.environ.get(ENV_RUN_DIR))


def main(argv: list[str] | None = None, environ=None) -> int:
    from dut_adapters.runtime.loop import main as runtime_main

    return runtime_main(PROG, "Host a firmware shared library (the fw_init/fw_step ABI) on the run's bus.",
                        _add_arguments, _make_firmware, argv, environ)


if __name__ == "__main__":
    sys.exit(main())
