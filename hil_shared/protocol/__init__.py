"""The harness protocol: one DBC, a generic codec, E2E counter and CRC."""

from hil_shared.protocol.codec import DEFAULT_DBC, STATUSES, Decoded, Protocol, default_protocol
from hil_shared.protocol.command import (COMMAND_SIGNALS, command_limit_mV, command_limit_V,
                                         command_resolution_V)
from hil_shared.protocol.e2e import (COUNTER_MODULO, CounterMonitor, FrameStats, check, counter_of, crc8_sae_j1850,
                                     frame_crc, protect)

__all__ = [
    "COMMAND_SIGNALS", "COUNTER_MODULO", "DEFAULT_DBC", "STATUSES", "CounterMonitor", "Decoded", "FrameStats",
    "Protocol", "check", "command_limit_V", "command_limit_mV", "command_resolution_V", "counter_of",
    "crc8_sae_j1850", "default_protocol", "frame_crc", "protect",
]
