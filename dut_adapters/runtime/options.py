"""The DUT runtime's options, declared once (:mod:`hil_shared.settings`): flags of every runtime-based DUT.

The control period and the bus come from the run (``HIL_PERIOD_S``, ``HIL_CAN_*``,
declared by :class:`hil_shared.run_settings.RunSettings` and borrowed here); the report
path from ``HIL_DUT_REPORT``.  The watchdog limits are the reference DUT's fault
detection (``docs/dut.md`` section 8); 0 turns a check off.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil_shared import settings
from hil_shared.protocol.codec import ENV_DBC
from hil_shared.rundir import ENV_DUT_REPORT
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting

D = ("dut",)


@dataclass(frozen=True)
class RuntimeOptions:
    """How the runtime talks, watches and reports (every DUT built on it takes these flags)."""

    period_s: float = borrow(RunSettings, "period_s", scopes=D)
    dbc: str | None = setting(None, "the DBC file (default: the packaged one)", kind="path", env=ENV_DBC, scopes=D)
    report_file: str | None = setting(None, "write the report here (else as the last line of stdout)", kind="path",
                                 env=ENV_DUT_REPORT, scopes=D)
    heartbeat_period_s: float = setting(0.02, "DutHeartbeat period", unit="s", min=1e-3, max=1.0, scopes=D)
    first_frame_timeout_s: float = setting(120.0, "exit 3 if no plant frame arrives within this time", unit="s",
                                           min=0.1, max=86_400.0, scopes=D)
    plant_silence_timeout_s: float = setting(10.0, "exit 3 if the plant, once heard, is silent this long",
                                             unit="s", min=0.1, max=86_400.0, scopes=D)
    max_missing_steps: int = setting(20, "fault frames_missing after N steps in a row without new PlantAnalog/"
                                     "PlantMotion, or a ForceSetpoint step jump > N (0 = never)", type=int, min=0,
                                     max=1_000_000, scopes=D)
    max_stale_steps: int = setting(50, "fault frames_stale after N steps in a row without fresh sensor frames "
                                   "(0 = never)", type=int, min=0, max=1_000_000, scopes=D)
    max_corrupt_in_row: int = setting(20, "fault e2e_error after N corrupt frames of one message in a row "
                                      "(0 = never)", type=int, min=0, max=1_000_000, scopes=D)
    sensor_check: bool = setting(True, "fault sensor_out_of_range when a sensor voltage leaves "
                                 "[sensor_low_mV, sensor_high_mV]", type=bool, scopes=D)
    sensor_low_mV: float = setting(20.0, "lowest plausible sensor voltage (below: open circuit)", unit="mV",
                                   min=-1e5, max=1e5, scopes=D)
    sensor_high_mV: float = setting(9980.0, "highest plausible sensor voltage (above: short to the supply)",
                                    unit="mV", min=-1e5, max=1e5, scopes=D)
    sensor_fault_samples: int = setting(3, "... for this many samples of one channel in a row", type=int, min=1,
                                        max=1_000_000, scopes=D)
    poll: bool = setting(False, "busy-poll the bus instead of waiting in select (faster lockstep, costs a CPU)",
                         type=bool, scopes=D)
    select_timeout_s: float = setting(2e-4, "longest wait in select between heartbeats and silence checks",
                                      unit="s", min=0.0, max=0.1, scopes=D)
    rt_priority: int = setting(0, "SCHED_FIFO priority of the DUT process (0 = normal scheduling)", type=int,
                               min=0, max=99, scopes=D)

    def __post_init__(self) -> None:
        settings.check(self, "DUT runtime options")
        if self.sensor_check and not self.sensor_low_mV < self.sensor_high_mV:
            from hil_shared.errors import ConfigError

            raise ConfigError(f"DUT runtime options: sensor_low_mV = {self.sensor_low_mV} must be below "
                              f"sensor_high_mV = {self.sensor_high_mV}")
