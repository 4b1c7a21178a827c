"""A correct DUT (``bad_dut_common``) that, from step ``BAD_AFTER_STEPS`` on, is short of CPU in one of two
ways, for telling a starved DUT from a slow one (``tests/test_host_starvation.py``):

* ``BURN_MS_PER_STEP``: it computes that long (a busy loop on the clock) before each answer: the firmware is
  too slow for the period, whatever the host does;
* ``STARVE_TRIGGER``: it creates that file, which sets the test's CPU hogs spinning on its core; it goes on
  answering at once, as far as it gets a CPU at all.

``PIN_CPU`` pins it to that CPU at its start and ``SELF_FIFO`` runs it at SCHED_FIFO 5 up to the trigger,
then at normal priority: a firmware that schedules itself (the harness's placement is turned off there) and
gets through its start-up at any load, then has only its fair share of a core the hogs hold.
"""
import os
import sys
import time

from bad_dut_common import BAD_AFTER_STEPS, Dut

BURN_S = float(os.environ.get("BURN_MS_PER_STEP", "0")) * 1e-3
TRIGGER = os.environ.get("STARVE_TRIGGER")
if os.environ.get("PIN_CPU"):
    os.sched_setaffinity(0, {int(os.environ["PIN_CPU"])})
if os.environ.get("SELF_FIFO"):
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))


def on_step(dut, step):
    if step < BAD_AFTER_STEPS:
        return None
    if TRIGGER and step == BAD_AFTER_STEPS:
        if os.environ.get("SELF_FIFO"):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        with open(TRIGGER, "w") as fh:
            fh.write(str(step))
    if BURN_S:
        end = time.perf_counter() + BURN_S
        while time.perf_counter() < end:
            pass
    return None


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
