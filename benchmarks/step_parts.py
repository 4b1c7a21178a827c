"""Cost of each part of one lockstep step, both sides, without the bus's system calls (a measurement).

    python benchmarks/step_parts.py [--calls 200] [--blocks 40] [--controller pid]

Each part runs on real objects (the plant, the emulator's ``PlantLink``, the DUT runtime's
``DutNode`` with the reference firmware) with frames the codec really made; only the bus is
replaced by one that keeps the frame and returns, so ``sendto`` and ``recv`` (several
microseconds each) are not in the figures (``step_cost.py`` and ``lockstep_speed.py`` have
them).  A figure is the best of ``--blocks`` blocks of ``--calls`` calls, per call: on a shared
host the best block is the one the other processes disturbed least, so the figure is close to
the part's own CPU cost even when the wall-clock benchmarks are not.

* ``plant_us``: ``Plant.step`` + ``sensor_voltages`` + ``truth_vector`` (one period);
* ``emulator_send_us``: ``PlantLink.send_step`` (clip, encode, pack and count the three frames);
* ``emulator_receive_us``: ``PlantLink.handle`` of a DutCommand;
* ``dut_step_us``: ``DutNode.on_frame`` of PlantAnalog, PlantMotion and ForceSetpoint of one step:
  decode and checks of the three, measurement path, control law, command encode and send;
* ``dut_command_us``: the last of those, the DutCommand's encode and send, alone.

Run it against two trees with ``PYTHONPATH=<tree>`` to compare them in one round.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


class _KeepBus:
    """Stands in for the bus endpoint: keeps the last frame sent, sends nothing."""

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> bool:
        self.sent.append((msg.arbitration_id, bytes(msg.data)))
        if len(self.sent) > 64:
            del self.sent[:-8]
        return True


def _best_us(fn, calls: int, blocks: int) -> float:
    best = float("inf")
    clock = time.perf_counter
    for _ in range(blocks):
        t0 = clock()
        for _ in range(calls):
            fn()
        best = min(best, clock() - t0)
    return best / calls * 1e6


def main(argv=None) -> int:
    from host import print_host

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--blocks", type=int, default=40)
    ap.add_argument("--controller", default="pid")
    args = ap.parse_args(argv)

    import can

    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from dut_adapters.runtime.node import DutNode
    from dut_adapters.runtime.options import RuntimeOptions
    from hil_shared.protocol.codec import Protocol
    from plant_emulator.link import PlantLink
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    print_host()
    proto = Protocol()
    period = 1e-3
    plant = Plant(load_plant_params(), period, seed=1)
    emu_bus, dut_bus = _KeepBus(), _KeepBus()
    link = PlantLink(emu_bus, proto)
    node = DutNode(ReferenceFirmware(ReferenceOptions(controller=args.controller), period),
                   RuntimeOptions(period_s=period, plant_silence_timeout_s=86400.0), Protocol(), dut_bus.send)

    def msg(aid: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=aid, data=data, is_extended_id=False)

    node.on_frame(msg(proto.frame_id("PlantStatus"), proto.encode("PlantStatus", {"State": 1, "Reason": 0,
                                                                                    "Step": 0}, 0)))
    state = {"n": 0}

    def plant_part() -> None:
        plant.step(0.5, 0.1, -0.1, 0.0)
        plant.sensor_voltages()
        plant.truth_vector()

    def send_part() -> None:
        state["n"] += 1
        link.send_step(state["n"], 1234.5, 2345.6, 3000.0, 2500.0, 12.5, 1000.0)

    frames = {}

    def make_step_frames() -> None:
        n = state["n"] = state["n"] + 1
        link.send_step(n, 1234.5, 2345.6, 3000.0, 2500.0, 12.5, 1000.0)
        frames["a"], frames["m"], frames["f"] = (msg(a, d) for a, d in emu_bus.sent[-3:])

    # the DUT parts get fresh frames of successive steps (made before the timed block)
    pending: list = []

    def dut_step_part() -> None:
        a, m, f = pending.pop()
        node.on_frame(a)
        node.on_frame(m)
        node.on_frame(f)

    answer = msg(proto.frame_id("DutCommand"), proto.encode("DutCommand", {"StepEcho": 0, "DriveCmd": 100.0,
                                                                             "Valve1Cmd": 2.0, "Valve2Cmd": -4.0}, 0))

    def receive_part() -> None:
        link.handle(answer)

    def command_part() -> None:
        node._send_command(state["n"], 0.1234, -0.5, 2.0)

    def refill(k: int) -> None:
        pending.clear()
        for _ in range(k):
            make_step_frames()
            pending.append((frames["a"], frames["m"], frames["f"]))
        pending.reverse()

    out = {"plant_us": _best_us(plant_part, args.calls, args.blocks),
           "emulator_send_us": _best_us(send_part, args.calls, args.blocks),
           "emulator_receive_us": _best_us(receive_part, args.calls, args.blocks),
           "dut_command_us": _best_us(command_part, args.calls, args.blocks)}
    best_step = float("inf")
    for _ in range(args.blocks):
        refill(args.calls)  # successive steps: the DUT's step-jump check never fires
        best_step = min(best_step, _best_us(dut_step_part, args.calls, 1))
    out["dut_step_us"] = best_step
    print(f"controller {args.controller}; best of {args.blocks} blocks of {args.calls} calls; DUT answered "
          f"{node.answered}, fault {node.fault}")
    for k, v in out.items():
        print(f"{k}: {v:.2f}")
    print_host("end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
