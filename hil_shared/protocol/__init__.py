"""The harness protocol: one DBC, a generic codec, E2E counter and CRC."""

from hil_shared.protocol.codec import DEFAULT_DBC, STATUSES, Decoded, Protocol, default_protocol
from hil_shared.protocol.e2e import COUNTER_MODULO, CounterMonitor, FrameStats, crc8_sae_j1850, frame_crc

__all__ = [
    "COUNTER_MODULO", "DEFAULT_DBC", "STATUSES", "CounterMonitor", "Decoded", "FrameStats", "Protocol",
    "crc8_sae_j1850", "default_protocol", "frame_crc",
]
