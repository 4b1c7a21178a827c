"""The harness protocol: one DBC, a generic codec, E2E counter and CRC."""

from hil_shared.protocol.codec import DEFAULT_DBC, STATUSES, Decoded, Protocol, default_protocol
from hil_shared.protocol.e2e import (COUNTER_MODULO, CounterMonitor, FrameStats, check, counter_of, crc8_sae_j1850,
                                     frame_crc, protect)

__all__ = [
    "COUNTER_MODULO", "DEFAULT_DBC", "STATUSES", "CounterMonitor", "Decoded", "FrameStats", "Protocol",
    "check", "counter_of", "crc8_sae_j1850", "default_protocol", "frame_crc", "protect",
]
