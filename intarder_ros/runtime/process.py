"""What the nodes of one process share, as one object the process makes and hands to every node.

`runner.run_nodes` makes it (the container hands in its choice of in-process delivery) and builds
each node with it (`process=`); a node built without one (a test, a tool) gets one of its own: DDS
only, its own cost account. Nothing of it is a module global, so the nodes of two processes' worth in
one interpreter (a test) never share a manager, an account or a stop.

- intra, intra_status: the in-process delivery manager (intra_process.Manager), or None for DDS only,
  and what was decided, shown on every node's /diagnostics;
- account: where the loop thread's time goes (cost_split.Account), or cost_split.Off (sim time);
- granted: what the OS granted of the real-time settings (realtime_settings.apply), on /diagnostics;
- request_stop: ends the spin loop (set by run_nodes; a node's stop_requested calls it);
- cycle: the container's real-time cycle (cycle.Cycle: the 1 kHz nodes stepped on a thread of its
  own), or None (a node alone: its own wall timer);
- bag: the bag recorder's frame sink (bags/can_frames.FrameSink), set by a recorder of this process
  that records /can/tx or /can/rx; a CAN gateway built after it hands it every frame it sends and
  receives (no DDS topic for them). None: no recorder here (its own process, --bag-process, --separate).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .cost_split import Account, Off
from .cycle import Cycle
from .intra_process import ALONE, Manager


@dataclass(eq=False)
class NodeProcess:
    intra: Manager | None = None
    intra_status: str = ALONE
    account: Account | Off = field(default_factory=Account)
    granted: dict[str, str] = field(default_factory=dict)
    request_stop: Callable[[], None] | None = None
    cycle: Cycle | None = None
    parameter_checks: list | None = None  # run_nodes: the nodes built so far, checked together (unknown_parameters)
    bag: Any = None  # bags/can_frames.FrameSink (not imported: runtime/ does not know the bags)

    def __post_init__(self) -> None:
        if self.intra is not None:
            self.intra.account = self.account  # one account a process: the deliveries count in it too

    @property
    def accounting(self) -> bool:
        """Whether the loop thread's time is split (real time)."""
        return isinstance(self.account, Account)

    def accounting_off(self) -> None:
        """Sim time: no cost split in this process (its figures mean nothing there, and the clock reads
        cost 5 % of a step). Before the nodes build their callbacks, which hold the account."""
        if isinstance(self.account, Account):
            self.account = Off()
            if self.intra is not None:
                self.intra.account = self.account
