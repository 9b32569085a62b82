"""The gateway's CAN frames into the bag of a recorder composed into the same process (doc/bags.md,
"CAN frames"): every frame a role sends goes to /can/tx, every frame it receives to /can/rx, as
can_msgs/msg/Frame with header.frame_id the role ("plant", "ecu").

The recorder offers its sink as process.bag (bags/can_frames.FrameSink); without one (the recorder in a
process of its own, one process per node, no bag) nothing here runs. The hooks run on python-can's
threads (the Notifier's receive thread, the periodic send tasks, the service and transport threads): they
copy the frame's fields into a tuple and queue it (the CDR is made on the bag's writer thread); they never
block and never raise (what goes wrong is counted in `errors`). Recording changes nothing on the bus: the
roles send what their configuration allows, at its rates, hook or no hook.
"""
from __future__ import annotations

from collections.abc import Callable

import can

from ...bags.can_frames import DATA_BYTES, RX_TOPIC, TX_TOPIC


class BagFrames:
    """The hooks of each role into `sink` (a FrameSink): `on_sent(side)` for the role's on_sent, `listener(side)`
    for its listeners. skipped: frames longer than 8 bytes (CAN FD: can_msgs/msg/Frame holds 8), not recorded."""

    def __init__(self, sink):
        self.sink = sink
        self.path = sink.path
        self.errors = 0
        self.skipped = 0

    @classmethod
    def of(cls, process) -> BagFrames | None:
        """The process's recorder (runtime/process.NodeProcess.bag), if it records /can/tx or /can/rx."""
        sink = getattr(process, "bag", None)
        return cls(sink) if sink is not None and sink.topics else None

    def hand_over(self, topic: str, side: str, msg: can.Message, wall_ns: int | None) -> None:
        """One frame to the sink (wall_ns: its own time stamp [ns, system clock], None: now)."""
        try:
            if len(msg.data) > DATA_BYTES:
                self.skipped += 1
                return
            self.sink.put(topic, wall_ns, (side, msg.arbitration_id, msg.is_remote_frame, msg.is_extended_id,
                                           msg.is_error_frame, msg.dlc, bytes(msg.data)))
        except Exception:  # noqa: BLE001 - a CAN thread must go on: counted
            self.errors += 1

    def on_sent(self, side: str) -> Callable[[can.Message], None]:
        """The role's on_sent hook: a frame it got onto the bus, now."""
        return lambda msg: self.hand_over(TX_TOPIC, side, msg, None)

    def listener(self, side: str) -> can.Listener:
        """A python-can listener for the role's Notifier: every frame it receives, at its receive stamp."""
        return _ReceivedFrames(self, side)


class _ReceivedFrames(can.Listener):
    def __init__(self, frames: BagFrames, side: str):
        self._frames, self._side = frames, side

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_rx:  # the role's own frame looped back (receive_own_messages): it is on /can/tx
            return
        stamp = msg.timestamp
        self._frames.hand_over(RX_TOPIC, self._side, msg, int(stamp * 1e9) if stamp else None)

    def stop(self) -> None:
        pass
