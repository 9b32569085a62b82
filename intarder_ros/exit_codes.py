"""The exit codes of every `intarder` command and node process: one home, one meaning a number.

README.md ("Exit codes") lists the same table, with the commands that return each code;
test/test_exit_codes.py keeps the two, and every command, on it. A number means the same in every
command that can return it: `intarder sim` uses 0-2, `intarder graph` all of them, `intarder ecu`
0 (stopped), 2 and 6. Commands and nodes return these members (or for_signal's codes); no other
module binds an exit code to a number of its own.
"""
from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0  # the run completed and every expect check passed
    CHECK_FAILED = 1  # the run completed and an expect check failed (a sweep: a case; a benchmark: a target)
    BAD_INPUT = 2  # bad input before the run: one line names the file, key or parameter and the valid range
    NODE_DIED = 3  # a node (or the container) died, or the harness was stopped before the end
    STALLED = 4  # the graph stalled (sim time) or a node hung (real time)
    BAG_NOT_CLOSED = 5  # the bag recorder did not close the bag cleanly (graph --bag, bag record)
    CAN_LINK = 6  # --can / intarder ecu: the ECU on the bus fell silent, or the bus was lost
    SIGHUP = 129  # stopped by SIGHUP (128 + 1), as a shell reports it
    INTERRUPTED = 130  # stopped by SIGINT, Ctrl-C (128 + 2)
    STDOUT_CLOSED = 141  # stdout closed by its reader (`intarder params | head`): 128 + SIGPIPE
    SIGTERM = 143  # stopped by SIGTERM (128 + 15)


def for_signal(signum: int) -> int:
    """The exit code after signal `signum`: 128 + the signal, as a shell reports it."""
    return 128 + int(signum)


def signal_of(code: int) -> int | None:
    """The signal a code of for_signal's reports (129..159: 1..31), else None: what a supervisor
    names when a child process ends with such a code."""
    signum = int(code) - 128
    return signum if 0 < signum < 32 else None
