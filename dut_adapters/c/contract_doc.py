"""The generated sections of the DUT contract (docs/dut.md) and of the C kit's guide (docs/c_dut_kit.md).

The wire contract is written once in code -- the DBC, the bus settings, the run and
runtime settings, the reference DUT's nominal file, python-can's own packing, the
firmware ABI's ctypes mirror -- and this module renders the tables a DUT author reads
from those, the same declarations the C kit's generated headers come from
(:mod:`.generate`).  Each section sits between two markers in the document::

    <!-- generated: NAME begin -->
    ...
    <!-- generated: NAME end -->

``python -m dut_adapters.c doc --write`` rewrites them; ``--check`` (and
``tests/test_dut_doc.py``) fails when a document differs from the code.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

from hil_shared.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
DUT_DOC = ROOT / "docs" / "dut.md"
KIT_DOC = ROOT / "docs" / "c_dut_kit.md"
CONTROLLERS_DOC = ROOT / "docs" / "controllers.md"
EXAMPLE_GROUP, EXAMPLE_PORT = "ff11::3a1f:9c2e:51d0:7b44", 53211
EXAMPLE_RUN_DIR = "runs/table1-1-pid_firmware-20260101-120000-1"


def begin(name: str) -> str:
    return f"<!-- generated: {name} begin -->"


def end(name: str) -> str:
    return f"<!-- generated: {name} end -->"


# ---------------------------------------------------------------------------
# sections


def environment() -> str:
    """The variables a DUT process is started with (ProcessAdapter.environment), with their declarations."""
    from dut_adapters.launch.process import ProcessAdapter
    from dut_adapters.runtime.options import RuntimeOptions
    from hil_shared import settings
    from hil_shared.bus import PYTHON_CAN_ENV_CHANNEL, PYTHON_CAN_ENV_CONFIG, PYTHON_CAN_ENV_INTERFACE, BusConfig
    from hil_shared.rundir import ENV_RUN_DIR
    from hil_shared.run_settings import RunSettings

    bus = BusConfig(channel=EXAMPLE_GROUP, port=EXAMPLE_PORT, options={})
    env = ProcessAdapter(["firmware"]).environment(bus, Path(EXAMPLE_RUN_DIR))
    meaning: dict[str, str] = {}
    for cls in (BusConfig, RunSettings, RuntimeOptions):
        for s in settings.settings_of(cls):
            if s.env:
                meaning.setdefault(s.env, s.key.description + (f" [{s.key.unit}]" if s.key.unit else ""))
    meaning[ENV_RUN_DIR] = "the run directory (the DUT may write files there)"
    meaning[PYTHON_CAN_ENV_INTERFACE] = "python-can's own variable: the same interface"
    meaning[PYTHON_CAN_ENV_CHANNEL] = "python-can's own variable: the same channel"
    meaning[PYTHON_CAN_ENV_CONFIG] = ("python-can's own variable: JSON of the other keyword arguments "
                                      "(`port`, `hop_limit`, `fd` on udp_multicast, plus any options)")
    rows = ["| variable | meaning | example |", "|---|---|---|"]
    for var, value in env.items():
        if var == "HIL_DBC":
            value = ".../site-packages/hil_shared/protocol/pcds.dbc"
        rows.append(f"| `{var}` | {meaning.get(var, '')} | `{value}` |")
    options = next(s for s in settings.settings_of(BusConfig) if s.name == "options")
    rows.append(f"| `{options.env}` | {options.key.description} (only when some are set) | `{{\"fd\": false}}` |")
    return "\n".join(rows)


def frames() -> str:
    from hil_shared.protocol.doc import frames_by_sender

    return frames_by_sender()


def datagram() -> str:
    from hil_shared.protocol.doc import datagram_anatomy

    return datagram_anatomy()


def _g(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}"


def scales() -> str:
    """Every wire signal's scale and the reference DUT's calibration of it (nominal_params.toml), and the force."""
    from dut_adapters.reference.calibration import RPM_TO_RAD_S
    from dut_adapters.reference.nominal import load_nominal_params
    from hil_shared.protocol.codec import Protocol

    v = load_nominal_params().values
    proto = Protocol()

    def sig(message: str, name: str):
        return proto.message(message).get_signal_by_name(name)

    def wire(message: str, name: str) -> str:
        s = sig(message, name)
        return (f"{s.scale:g} {s.unit} per bit, {'signed' if s.is_signed else 'unsigned'} {s.length} bits "
                f"({s.minimum:g} .. {s.maximum:g} {s.unit})")

    p_gain, p_off = v["sensors.pressure_gain_mV_per_Pa"], v["sensors.pressure_offset_mV"]
    t_gain, t_off = v["sensors.ptank_gain_mV_per_Pa"], v["sensors.ptank_offset_mV"]
    x_gain, x_off = v["sensors.position_gain_mV_per_m"], v["sensors.position_offset_mV"]
    from dut_adapters.runtime.node import U_LIMIT_MV

    p_tank = v["tank.p_tank"]
    rows = [
        "| signal | on the wire | reference calibration (`sensors.*`), runtime limit | for example |",
        "|---|---|---|---|",
        f"| PlantAnalog.P1Voltage, P2Voltage | {wire('PlantAnalog', 'P1Voltage')} | "
        f"p = (U - {p_off:g} mV) / {_g(p_gain * 1e3)} mV/kPa (`pressure_gain_mV_per_Pa` = {p_gain:g}) | "
        f"{_g(10000.0 / p_gain / 1e6)} MPa at 10 V; 1 mV = {_g(1.0 / p_gain / 1e3)} kPa |",
        f"| PlantAnalog.TankVoltage | {wire('PlantAnalog', 'TankVoltage')} | "
        f"p_tank = (U - {t_off:g} mV) / {_g(t_gain * 1e3)} mV/kPa (`ptank_gain_mV_per_Pa` = {t_gain:g}) | "
        f"{_g(p_tank / 1e5)} bar = {_g(t_off + t_gain * p_tank)} mV; {_g(10000.0 / t_gain / 1e6)} MPa at 10 V |",
        f"| PlantMotion.LoadPosVoltage | {wire('PlantMotion', 'LoadPosVoltage')} | "
        f"x_L = (U - {x_off:g} mV) / {_g(x_gain / 1e3)} mV/mm (`position_gain_mV_per_m` = {x_gain:g}) | "
        f"0 .. 10 V = {_g(-x_off / x_gain * 1e3)} .. {_g((10000.0 - x_off) / x_gain * 1e3)} mm |",
        f"| PlantMotion.MotorSpeed | {wire('PlantMotion', 'MotorSpeed')} | "
        f"w = n * 2 pi / 60 = n * {RPM_TO_RAD_S:.6f} rad/s | positive: the pump moves oil from chamber 2 to "
        f"chamber 1 |",
        f"| ForceSetpoint.ForceRef | {wire('ForceSetpoint', 'ForceRef')} | F_ref in N | positive: push the piston out |",
        f"| DutCommand.DriveCmd | {wire('DutCommand', 'DriveCmd')} | the DUT runtime saturates to "
        f"+-{U_LIMIT_MV:g} mV | positive: pump 2 -> 1, F rises |",
        f"| DutCommand.Valve1Cmd, Valve2Cmd | {wire('DutCommand', 'Valve1Cmd')} | the DUT runtime saturates to "
        f"+-{U_LIMIT_MV:g} mV | positive: the chamber is supplied (p_s), negative: drained (return) |",
    ]
    A1, A2 = v["cylinder.A1"], v["cylinder.A2"]
    force = [
        "",
        f"The force the DUT controls is the cylinder's output force **F = A1 p1 - A2 p2** (paper eq. 24), "
        f"p1 the rodless-chamber and p2 the rod-chamber gauge pressure, positive pushing the piston out. "
        f"The reference DUT's areas (`cylinder.A1`, `cylinder.A2`): A1 = {_g(A1 * 1e4)} cm^2 "
        f"({_g(2e3 * math.sqrt(A1 / math.pi), 3)} mm bore), A2 = {_g(A2 * 1e4)} cm^2 (the annulus); with both "
        f"chambers at the tank pressure ({_g(p_tank / 1e5)} bar) F = {_g((A1 - A2) * p_tank)} N, and "
        f"1000 N with p2 there takes p1 = {_g((1000.0 + A2 * p_tank) / A1 / 1e6)} MPa "
        f"(P1Voltage = {_g(p_off + p_gain * (1000.0 + A2 * p_tank) / A1)} mV).",
    ]
    return "\n".join(rows + force)


def timeouts() -> str:
    """The plant's and the runner's time limits a DUT lives with (RunSettings)."""
    from hil_shared import settings
    from hil_shared.run_settings import RunSettings

    names = ("startup_timeout_s", "lockstep_timeout_s", "command_timeout_periods", "heartbeat_timeout_s",
             "dut_exit_grace_s", "stop_timeout_s")
    decls = {s.name: s for s in settings.settings_of(RunSettings)}
    rows = ["| setting | `hil run` flag | default | meaning |", "|---|---|---|---|"]
    for name in names:
        s = decls[name]
        default = "see meaning" if s.key.default is None else f"{s.key.default:g} {s.key.unit or ''}"
        rows.append(f"| `{name}` | `{s.flag}` | {default} | {s.key.description} |")
    return "\n".join(rows)


def runtime_options() -> str:
    from dut_adapters.runtime.options import RuntimeOptions
    from hil_shared import settings

    return settings.markdown_table(RuntimeOptions)


def abi_layout() -> str:
    """The firmware ABI's structures, field by field (dut_adapters/launch/sharedlib.py's ctypes mirror of hil_dut.h)."""
    import ctypes

    from dut_adapters.launch.sharedlib import ABI_STRUCTS

    c_types = [(ctypes.c_uint32, "uint32_t"), (ctypes.c_int32, "int32_t"), (ctypes.c_uint64, "uint64_t"),
               (ctypes.c_double, "double"), (ctypes.c_char_p, "const char *"),
               (ctypes.POINTER(ctypes.c_char_p), "char *const *")]
    rows = ["| struct | field | C type | offset | size |", "|---|---|---|---|---|"]
    for cname, cls in ABI_STRUCTS.items():
        for i, (field, ctype) in enumerate(cls._fields_):
            head = f"`{cname}` ({ctypes.sizeof(cls)} bytes)" if i == 0 else ""
            desc = getattr(cls, field)
            c_name = next(name for t, name in c_types if t is ctype)
            rows.append(f"| {head} | `{field}` | `{c_name}` | {desc.offset} | {desc.size} |")
    return "\n".join(rows)


def controllers() -> str:
    """The reference firmware's registered control laws (dut_adapters.reference.control.registry)."""
    from dut_adapters.reference.control import control_laws

    rows = ["| name | paper form | the paper's compensators | our additions | what it is |", "|---|---|---|---|---|"]
    for law in control_laws():
        rows.append(f"| `{law.name}` | {'yes' if law.paper_form else f'no (extends `{law.extends}`)'} | "
                    f"{', '.join(law.features) or 'none'} | {', '.join(law.additions) or 'none'} | {law.description} |")
    return "\n".join(rows)


#: document -> {section name: renderer}
SECTIONS: dict[Path, dict[str, Callable[[], str]]] = {
    DUT_DOC: {"environment": environment, "frames": frames, "scales": scales, "datagram": datagram,
              "timeouts": timeouts, "runtime-options": runtime_options},
    KIT_DOC: {"abi-layout": abi_layout},
    CONTROLLERS_DOC: {"controllers": controllers},
}


def update(text: str, sections: dict[str, Callable[[], str]], where: str) -> str:
    """``text`` with every section between its markers replaced by the code's rendering."""
    for name, render in sections.items():
        b, e = begin(name), end(name)
        if text.count(b) != 1 or text.count(e) != 1 or text.index(b) > text.index(e):
            raise ConfigError(f"{where}: needs exactly one '{b}' followed by one '{e}'")
        head, rest = text.split(b, 1)
        _, tail = rest.split(e, 1)
        text = f"{head}{b}\n{render()}\n{e}{tail}"
    return text


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m dut_adapters.c doc",
                                     description="Regenerate (or check) the generated sections of docs/dut.md "
                                                 "and docs/c_dut_kit.md.")
    parser.add_argument("--write", action="store_true", help="rewrite the documents in place")
    args = parser.parse_args(argv)
    stale = []
    for path, sections in SECTIONS.items():
        text = path.read_text()
        new = update(text, sections, str(path))
        if new != text:
            stale.append(path)
            if args.write:
                path.write_text(new)
    for path in stale:
        print(f"{path}: {'rewritten' if args.write else 'differs from the code'}")
    return 0 if args.write or not stale else 1
