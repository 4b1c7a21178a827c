"""The command limit of the drive and the valves, as the DBC declares it.

DutCommand's DriveCmd, Valve1Cmd and Valve2Cmd each carry a ``CommandLimit``
signal attribute (in the signal's unit, mV): the full scale the actuators
accept, +-10 V.  The signal's own range is wider (the 14-bit field reaches
+-16.4 V) so that a DUT sending an out-of-range command can still be encoded
and seen saturating.  This module is the one place that reads the limit; the
plant, its interlock and the reference controllers import it from here.
"""

from __future__ import annotations

from functools import lru_cache

from hil_shared.errors import ProtocolError
from hil_shared.protocol.codec import default_protocol

#: the DutCommand signals that carry a command voltage
COMMAND_SIGNALS = ("DriveCmd", "Valve1Cmd", "Valve2Cmd")
_MV_PER_V = 1000.0


@lru_cache(maxsize=4)
def _limit_and_scale_mV(dbc_path: str | None) -> tuple[float, float]:
    msg = default_protocol(dbc_path).message("DutCommand")
    found = set()
    for name in COMMAND_SIGNALS:
        sig = msg.get_signal_by_name(name)
        attr = sig.dbc.attributes.get("CommandLimit") if sig.dbc else None
        if attr is None:
            raise ProtocolError(f"DutCommand.{name} has no CommandLimit attribute in the DBC")
        limit = float(attr.value)
        if sig.unit != "mV" or not (0 < limit <= sig.maximum and -limit >= sig.minimum) or limit % sig.scale:
            raise ProtocolError(f"DutCommand.{name}: CommandLimit {limit:g} must be a positive multiple of the "
                                f"scale {sig.scale:g} mV within [{sig.minimum:g}, {sig.maximum:g}] mV")
        found.add((limit, float(sig.scale)))
    if len(found) != 1:
        raise ProtocolError(f"DutCommand's command signals disagree on CommandLimit or scale: {sorted(found)}")
    return found.pop()


def command_limit_mV(dbc_path: str | None = None) -> float:
    """The +- full scale of the drive and valve commands [mV] (DBC ``CommandLimit``)."""
    return _limit_and_scale_mV(dbc_path)[0]


def command_limit_V(dbc_path: str | None = None) -> float:
    """The +- full scale of the drive and valve commands [V]: 10.0 for the harness DBC."""
    return _limit_and_scale_mV(dbc_path)[0] / _MV_PER_V


def command_resolution_V(dbc_path: str | None = None) -> float:
    """One step of a command signal on the wire [V] (the DBC scale: 2 mV)."""
    return _limit_and_scale_mV(dbc_path)[1] / _MV_PER_V
