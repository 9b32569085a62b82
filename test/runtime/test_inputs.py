"""A loop node's input rules driven by hand, in this process (runtime/inputs.py, doc/faults.md): the
toy loop node of loop_toy.py, scripted messages, as JointState objects and as raw CDR bytes.

- sim time: the first valid message for a stamp wins; a later different one is refused and counted,
  an identical repeat is no news;
- garbage (NaN, out of range, wrong layout, not a JointState) is refused and counted and never takes
  the place of a valid message; a stamp too far ahead of the node's time is refused before it is parsed;
- sim time: a stamp whose message was rejected is filled from the stamp before only once the writer
  has moved past it (evidence from the messages, never the wall clock);
- real time: garbage and stamps outside the window around the clock are refused, counted, never
  used, and do not keep an input fresh or step a follower.
"""
from __future__ import annotations

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from intarder_ros.runtime.graph_node import ERROR
from intarder_ros.runtime.inputs import PAST_WINDOW_NS
from intarder_ros.runtime.messages import set_stamp
from intarder_ros.runtime.qos import FAST_WINDOW_NS, SLOW_NS, SLOW_WINDOW_NS

from .loop_toy import A_MAX, FAST, SLOW, TICK_S, Toy, ToyFollower, diagnostics, fast_msg, feed, fire, slow_msg, watch

MS = 1_000_000  # [ns]
FORMS = {"JointState": False, "raw CDR": True}
RECHECK_S = 0.1  # sim time: the wall timer on which a node looks again whether its inputs are there


def a_values(node) -> list[float]:
    """FAST's value each step after step 0 took."""
    return [a for _, _, a, _ in node.out[1:]]


def rejected(node, topic: str) -> int:
    return node.health.rejected.get(topic, 0)


def garbage(t_ns: int, raw: bool) -> dict:
    """Messages for stamp t_ns that a FAST input must refuse, by what is wrong with them."""
    other = JointState()
    set_stamp(other, t_ns)
    other.name = ["some_joint", "another_joint"]  # not our joints
    other.effort = [1.0, 0.0]
    out = {"NaN": fast_msg(t_ns, float("nan"), raw), "out of range": fast_msg(t_ns, A_MAX + 1.0, raw),
           "other joints": bytes(serialize_message(other)) if raw else other}
    if raw:
        out["not a JointState"] = b"\x00\x01\x00\x00garbage"
    return out


# --- sim time --------------------------------------------------------------------------------------


@pytest.mark.parametrize("form", list(FORMS))
def test_sim_time_the_first_valid_message_for_a_stamp_wins(make_node, form):
    """Sim time: for each stamp the first valid message is kept; a later, different one (a second
    publisher, a restarted peer) is refused and counted, and an identical repeat (DDS history after a
    restart) is no news. Otherwise the value a step uses would depend on which message came last."""
    raw = FORMS[form]
    node = make_node(Toy, sim_time=True, raw=raw)
    feed(node, FAST, fast_msg(0, 1.0, raw))
    feed(node, FAST, fast_msg(0, 2.0, raw))  # different: refused
    feed(node, FAST, fast_msg(0, 1.0, raw))  # the same again: not counted
    feed(node, FAST, fast_msg(MS, 3.0, raw))
    feed(node, FAST, fast_msg(MS, 4.0, raw))  # different: refused
    feed(node, SLOW, slow_msg(0, 7.0))
    feed(node, SLOW, slow_msg(0, 8.0))  # different: refused
    assert node.out[1:] == [(1, MS, 1.0, 7.0), (2, 2 * MS, 3.0, 7.0)]
    assert node.health.rejected == {FAST: 2, SLOW: 1}


@pytest.mark.parametrize("form", list(FORMS))
def test_sim_time_garbage_is_refused_counted_and_never_used(make_node, form):
    """Sim time: a message that fails its checks is refused and counted; the step that needs its stamp
    holds (nothing is guessed), and a valid message for that stamp that comes after the garbage is
    taken: a rejected message never takes the place of a valid one, before or after it."""
    raw = FORMS[form]
    node = make_node(Toy, sim_time=True, raw=raw)
    feed(node, SLOW, slow_msg(0, 7.0))
    bad = garbage(0, raw)
    for msg in bad.values():
        feed(node, FAST, msg)
    assert len(node.out) == 1, "no step on garbage"
    assert rejected(node, FAST) == len(bad)
    feed(node, FAST, fast_msg(0, 1.0, raw))
    assert node.out[1:] == [(1, MS, 1.0, 7.0)]
    for msg in garbage(MS, raw).values():  # garbage for a stamp the node is waiting for
        feed(node, FAST, msg)
    assert len(node.out) == 2
    feed(node, FAST, fast_msg(MS, 2.0, raw))
    assert a_values(node) == [1.0, 2.0]
    assert rejected(node, FAST) == 2 * len(bad)
    diag = diagnostics(node)[1]
    assert diag[f"rejected {FAST}"] == str(2 * len(bad))


def test_sim_time_a_stamp_too_far_ahead_is_refused_and_never_used(make_node):
    """Sim time: a message stamped more than its window (20 ms at 1 kHz, 300 ms at 10 Hz) ahead of the
    node's time cannot be a peer's (the peers wait for this node): it is refused, counted and not kept,
    so when the node reaches that stamp it waits for the peer's own message instead of using it."""
    node = make_node(Toy, sim_time=True)
    feed(node, SLOW, slow_msg(0, 7.0))
    feed(node, FAST, fast_msg(0, 1.0))  # step 1: the node's time is 1 ms
    feed(node, FAST, fast_msg(MS + FAST_WINDOW_NS + MS, 4.4))  # 22 ms: beyond 1 ms + 20 ms
    feed(node, SLOW, slow_msg(MS + SLOW_WINDOW_NS + 100 * MS, 50.0))  # 400 ms: beyond 1 ms + 300 ms
    assert node.health.rejected == {FAST: 1, SLOW: 1}
    for j in range(1, 22):
        feed(node, FAST, fast_msg(j * MS, 1.0))
    assert node.k == 22, "step 23 waits for FAST at 22 ms"
    feed(node, FAST, fast_msg(22 * MS, 2.0))
    assert node.out[-1] == (23, 23 * MS, 2.0, 7.0)
    assert 4.4 not in a_values(node)


def test_sim_time_a_rejected_stamp_is_filled_only_once_its_writer_moved_on(make_node):
    """Sim time: a stamp whose only message was garbage is filled with the topic's value at the stamp
    before, and only once a valid message for a later stamp has come (a writer's messages arrive in
    order: its message for that stamp was the garbage). Until then the step holds; the fill is counted
    on /diagnostics. No wall-clock wait decides it, so the values never depend on timing."""
    node = make_node(Toy, sim_time=True)
    feed(node, SLOW, slow_msg(0, 7.0))
    feed(node, FAST, fast_msg(0, 1.0))
    feed(node, FAST, fast_msg(MS, float("nan")))
    feed(node, SLOW, slow_msg(SLOW_NS, 8.0))  # news on another input: the node looks again
    fire(node, RECHECK_S)  # and again, as its wall timer makes it
    assert len(node.out) == 2, "step 2 holds: the writer may still send a valid message for 1 ms"
    feed(node, FAST, fast_msg(2 * MS, 3.0))  # the writer moved on
    assert a_values(node) == [1.0, 1.0, 3.0]  # step 2 took the value at 0 ms
    diag = diagnostics(node)[1]
    assert diag[f"substituted stamps {FAST}"] == "1"
    assert diag[f"rejected {FAST}"] == "1"


# --- real time -------------------------------------------------------------------------------------


def test_real_time_garbage_and_stamps_outside_the_window_are_refused_and_never_used(make_node, clock):
    """Real time: a message that fails its checks, or stamped more than its window ahead of the clock
    or more than PAST_WINDOW_NS behind it (another graph on this ROS domain, a replayed bag), is
    refused and counted; the steps go on with the newest valid value. A message inside the window is
    taken."""
    node = make_node(Toy)
    now = clock.advance_ms(1)
    feed(node, FAST, fast_msg(now, 1.0))
    bad = list(garbage(now, False).values()) + [fast_msg(now + FAST_WINDOW_NS + MS, 2.0),
                                                fast_msg(now - PAST_WINDOW_NS - MS, 2.0)]
    for msg in bad:
        feed(node, FAST, msg)
    fire(node, TICK_S)
    assert a_values(node) == [1.0]
    feed(node, FAST, fast_msg(now + FAST_WINDOW_NS // 2, 3.0))  # 10 ms ahead: inside the window
    clock.advance_ms(1)
    fire(node, TICK_S)
    assert a_values(node) == [1.0, 3.0]
    diag = diagnostics(node)[1]
    assert diag[f"rejected {FAST}"] == str(len(bad))


def test_real_time_garbage_does_not_keep_an_input_fresh(make_node, clock):
    """Real time: only an accepted message refreshes an input, so a producer that sends nothing but
    garbage goes stale like a silent one (the safe state, ERROR), its garbage counted."""
    node = make_node(Toy)
    for i in range(200):
        now = clock.advance_ms(1)
        feed(node, FAST, fast_msg(now, 2.0) if i < 50 else fast_msg(now, float("nan")))
        if now % 20_000_000 == 0:
            watch(node)
        fire(node, TICK_S)
    assert a_values(node)[-1] == 0.0
    level, diag = diagnostics(node)
    assert level == ERROR
    assert diag[f"rejected {FAST}"] == "150"


def test_real_time_a_rejected_trigger_steps_no_follower(make_node, clock):
    """Real time: a follower steps on its trigger's accepted messages only: garbage on the trigger
    (or one stamped outside the window) neither steps it nor moves the stamp it counts periods from."""
    node = make_node(ToyFollower)
    feed(node, FAST, fast_msg(clock.now, 1.0))  # the pacer's step 0
    feed(node, FAST, fast_msg(clock.advance_ms(1), 1.0))
    assert len(node.out) == 2
    now = clock.advance_ms(1)
    for msg in garbage(now, False).values():
        feed(node, FAST, msg)
    feed(node, FAST, fast_msg(now + FAST_WINDOW_NS + MS, 1.0))
    assert len(node.out) == 2
    feed(node, FAST, fast_msg(now, 2.0))
    assert node.out[-1] == (2, now + MS, 2.0, 0.0)  # one period on from the last accepted trigger
