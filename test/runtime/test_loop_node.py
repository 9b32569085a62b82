"""The loop node's time modes driven by hand, in this process (runtime/loop_node.py; the modes are
described in runtime/__init__.py): a toy model (loop_toy.py), a fake clock, scripted inputs.

- real time: a late tick catches up the steps it missed (at most MAX_CATCHUP), a longer stall is
  skipped and reported as model time skipped; a follower steps as far as its trigger's stamp advanced;
- real time: an input older than its window is stale (ERROR, the safe state, the stale time counted)
  until a fresh message comes; a check that runs late judges nothing; a follower judges against its trigger;
- sim time: step k is computed only when every input is held at the stamp it needs, so any order of
  arrival gives the same outputs, and a missing input holds the step.
"""
from __future__ import annotations

import random

import pytest

from intarder_ros.runtime.graph_node import ERROR, OK, WARN
from intarder_ros.runtime.loop_node import CATCHUP_KEY, SKIPPED_KEY, STALE_CHECK_S, STALE_KEY
from intarder_ros.runtime.qos import FAST_NS, MAX_CATCHUP, SLOW_NS, input_window_ns

from .loop_toy import FAST, SLOW, TICK_S, Toy, ToyFollower, diagnostics, fast_msg, feed, fire, slow_msg, watch

MS = 1_000_000  # [ns]
CHECK_NS = round(STALE_CHECK_S * 1e9)


def run_ms(node, clock, ms: int, a: float | None = None) -> None:
    """ms milliseconds of a real-time pacer: each millisecond the clock moves on, FAST brings a message
    stamped now carrying `a` (None: nothing comes), the staleness check fires on its 20 ms and the tick fires."""
    for _ in range(ms):
        now = clock.advance_ms(1)
        if a is not None:
            feed(node, FAST, fast_msg(now, a))
        if now % CHECK_NS == 0:
            watch(node)
        fire(node, TICK_S)


def offsets_ms(out, t0: int) -> list[float]:
    """The outputs' stamps in ms after t0."""
    return [(t - t0) / MS for _, t, *_ in out]


# --- real time: catch-up ------------------------------------------------------------------------


def test_a_late_tick_catches_up_and_a_longer_stall_is_skipped_and_reported(make_node, clock):
    """Model time follows the wall clock: a tick 10 ms late steps the 10 missed steps at once, each
    published with its own model time; a stall longer than MAX_CATCHUP steps only MAX_CATCHUP (the
    newest) and the rest is skipped, counted and reported as model time skipped on /diagnostics.
    Without the catch-up a late pacer would lose model time; without the cap a debugger stop would be
    worked off in one endless burst."""
    node = make_node(Toy)
    t0 = clock.now
    feed(node, FAST, fast_msg(t0, 1.0))
    for late_ms in (1, 1, 10, MAX_CATCHUP + 750, 1):
        clock.advance_ms(late_ms)
        fire(node, TICK_S)
    ks = [k for k, *_ in node.out]
    assert ks == list(range(len(ks))), "every step is published once, catch-up steps included"
    assert len(ks) == 1 + 2 + 10 + MAX_CATCHUP + 1
    stamps = offsets_ms(node.out[1:], t0)
    skipped_ms = 750
    assert stamps == ([1, 2] + list(range(3, 13)) +
                      list(range(13 + skipped_ms, 13 + skipped_ms + MAX_CATCHUP)) + [13 + skipped_ms + MAX_CATCHUP])
    assert all(a == 1.0 for _, _, a, _ in node.out[1:]), "catch-up steps hold the inputs as they were"
    diag = diagnostics(node)[1]
    assert diag[SKIPPED_KEY] == "0.750"
    assert diag["skipped steps"] == "750"
    assert diag[CATCHUP_KEY] == "2"  # the 10 ms tick and the stall


def test_timer_jitter_around_a_period_boundary_steps_once_a_tick(make_node, clock):
    """Ticks that come up to 0.4 ms early or late step once each, and count no catch-up: rounding to
    the nearest period keeps jitter around a boundary from alternating 0 and 2 steps (a doubled
    output and a skipped one every other millisecond)."""
    node = make_node(Toy)
    t0 = clock.now
    feed(node, FAST, fast_msg(t0, 1.0))
    jitter_ms = [0.0, 0.4, -0.4, 0.3, -0.3, 0.4, -0.4, 0.0]
    for i, j in enumerate(jitter_ms, start=1):
        clock.now = t0 + round((i + j) * MS)
        n = len(node.out)
        fire(node, TICK_S)
        assert len(node.out) == n + 1, f"tick {i} ({j:+} ms) stepped {len(node.out) - n} times"
    assert offsets_ms(node.out[1:], t0) == list(range(1, len(jitter_ms) + 1))
    assert diagnostics(node)[1][CATCHUP_KEY] == "0"


def test_a_follower_steps_as_far_as_its_trigger_advanced(make_node, clock):
    """A follower (pacing by its trigger input) steps as many periods as the trigger's stamp advanced,
    its outputs one period after the trigger's; beyond MAX_CATCHUP the rest is skipped and reported; a
    trigger not after the last one (a duplicate, a second publisher) is rejected and steps nothing.
    The pacer's first message (its step 0 at start-up) steps nothing: the gap to its next is the start."""
    node = make_node(ToyFollower)
    t0 = clock.now
    feed(node, FAST, fast_msg(t0, 1.0))
    assert len(node.out) == 1  # only our own step 0
    for advance_ms in (1, 10, MAX_CATCHUP + 750):
        feed(node, FAST, fast_msg(clock.advance_ms(advance_ms), 1.0))
    stamps = offsets_ms(node.out[1:], t0)
    assert stamps == [2] + list(range(3, 13)) + list(range(13 + 750, 13 + 750 + MAX_CATCHUP))
    for stamp in (clock.now, clock.now - MS):  # the same stamp again, and an older one
        feed(node, FAST, fast_msg(stamp, 1.0))
    assert len(node.out) == 1 + 1 + 10 + MAX_CATCHUP
    diag = diagnostics(node)[1]
    assert diag[f"rejected {FAST}"] == "2"
    assert diag[SKIPPED_KEY] == "0.750"
    assert diag[CATCHUP_KEY] == "2"


# --- real time: staleness ----------------------------------------------------------------------


def test_a_stale_input_brings_the_safe_state_and_a_fresh_one_clears_it(make_node, clock):
    """An input whose newest message is older than stale_after_fast_s (0.1 s) at a staleness check
    (every 20 ms) is stale: from that check on the steps run in the node's safe state (the toy's a = 0),
    the node reports ERROR and counts the stale model time; the first check after a fresh message
    clears it. Without it a bench whose controller died would keep braking on the last command."""
    node = make_node(Toy)
    run_ms(node, clock, 110, a=2.0)  # the last message at +110 ms
    assert {a for _, _, a, _ in node.out[1:]} == {2.0}
    assert node.health.level == OK
    n = len(node.out)
    run_ms(node, clock, 200)  # silent: the check at +220 ms finds it 110 ms old
    assert [a for _, _, a, _ in node.out[n:]] == [2.0] * 109 + [0.0] * 91
    level, diag = diagnostics(node)
    assert level == ERROR
    assert diag[STALE_KEY] == "0.091"
    assert diag[f"stale {FAST} [s]"] == "0.091"
    n = len(node.out)
    run_ms(node, clock, 40, a=3.0)  # fresh from +311 ms; the check at +320 ms clears it
    assert [a for _, _, a, _ in node.out[n:]] == [0.0] * 9 + [3.0] * 31
    level, diag = diagnostics(node)
    assert level == OK
    assert diag[STALE_KEY] == "0.100"  # counted no further once fresh


def test_a_staleness_check_that_runs_late_judges_nothing(make_node, clock):
    """A check that comes more than the stale limit after the last one (this process was stalled)
    judges nothing: the producers had no chance to answer either, so the catch-up burst after our own
    stall runs on the held inputs, not in the safe state. The next check on time judges again."""
    node = make_node(Toy)
    run_ms(node, clock, 100, a=2.0)  # last check and last message at +100 ms
    clock.advance_ms(150)  # stalled 150 ms: no check, no tick
    watch(node)  # late: judges nothing, though the input is 150 ms old
    n = len(node.out)
    fire(node, TICK_S)
    assert [a for _, _, a, _ in node.out[n:]] == [2.0] * 150
    assert diagnostics(node)[1][STALE_KEY] == "0.000"
    n = len(node.out)
    run_ms(node, clock, 20)  # the check at +260 ms is on time: now it is stale
    assert [a for _, _, a, _ in node.out[n:]] == [2.0] * 9 + [0.0] * 11
    assert diagnostics(node)[0] == ERROR


def test_a_follower_judges_its_inputs_against_its_trigger(make_node, clock):
    """A follower judges its other inputs' age at its trigger's newest message, not at the wall clock:
    while the pacer is silent nothing is expected of the producers that follow it too, and the
    catch-up burst after the pacer's stall is not counted stale. Once the pacer steps again, an input
    older than its limit (stale_after_slow_s, 0.5 s, for a 10 Hz one) at the trigger is stale."""
    node = make_node(ToyFollower)
    t0 = clock.now
    feed(node, SLOW, slow_msg(t0, 4.0))  # the only SLOW message: +0 ms

    def trigger_ms(ms):
        for _ in range(ms):
            now = clock.advance_ms(1)
            feed(node, FAST, fast_msg(now, 1.0))
            if now % CHECK_NS == 0:
                watch(node)

    trigger_ms(400)  # SLOW 400 ms old at the trigger: fresh
    for _ in range(10):  # the pacer silent 200 ms, the checks on time: SLOW is 600 ms old on the wall clock
        clock.advance_ms(20)
        watch(node)
    trigger_ms(1)  # the pacer is back: a burst of 201 steps
    assert len(node.out) == 1 + 399 + 201  # the first trigger (the pacer's step 0) steps nothing
    diag = diagnostics(node)[1]
    assert diag[STALE_KEY] == "0.000"
    assert f"stale {SLOW} [s]" not in diag
    trigger_ms(39)  # the check at +620 ms: SLOW 620 ms old at the trigger
    level, diag = diagnostics(node)
    assert level == ERROR
    assert diag[f"stale {SLOW} [s]"] == "0.020"


# --- sim time: the lockstep ---------------------------------------------------------------------


def a_at(j: int) -> float:
    """FAST's value at stamp j ms: different from its neighbours'."""
    return (j % 47) / 10


def b_at(s: int) -> float:
    """SLOW's value at slot s."""
    return 10.0 + s


def expected(n: int) -> list[tuple]:
    """Steps 1..n: step k at k ms, with FAST at (k - 1) ms and SLOW at its slot."""
    return [(k, k * FAST_NS, a_at(k - 1), b_at((k - 1) // 100)) for k in range(1, n + 1)]


def peer_messages(n: int) -> list[tuple]:
    """(topic, stamp, value) of what the peers send for steps 1..n."""
    return ([(FAST, j * FAST_NS, a_at(j)) for j in range(n)] +
            [(SLOW, s * SLOW_NS, b_at(s)) for s in range((n - 1) // 100 + 1)])


def send(node, topic: str, t_ns: int, value: float) -> None:
    feed(node, topic, fast_msg(t_ns, value) if topic == FAST else slow_msg(t_ns, value))


def deliver(node, messages: list[tuple], pick) -> None:
    """Hand over every message in the order `pick` chooses among those a peer could have sent by now
    (stamped inside the node's lockstep window: peers wait for this node, they cannot run further ahead)."""
    pending = list(messages)
    while pending:
        ready = [m for m in pending if m[1] <= node.k * node.period_ns + input_window_ns(m[0])]
        assert ready, f"lockstep stalled at step {node.k} with {len(pending)} messages pending"
        m = pick(ready)
        pending.remove(m)
        send(node, *m)


def _seeded(seed):
    rng = random.Random(seed)
    return lambda ready: rng.choice(ready)


ORDERS = {
    "publish order": lambda ready: min(ready, key=lambda m: (m[1], m[0])),
    "newest first": lambda ready: max(ready, key=lambda m: (m[1], m[0])),
    "slow last": lambda ready: min(ready, key=lambda m: (m[0] == SLOW, m[1])),
    "random 1": _seeded(1),
    "random 2": _seeded(2),
}


@pytest.mark.parametrize("order", list(ORDERS))
def test_any_order_of_arrival_gives_the_same_outputs(make_node, order):
    """Sim time: a node computes step k only with every input at the stamp step k needs, so the
    outputs do not depend on the order the messages arrive in (scheduling, load, a peer's restart):
    the same scenario gives the same numbers. 350 steps: three 10 Hz slot changes."""
    node = make_node(Toy, sim_time=True)
    deliver(node, peer_messages(350), ORDERS[order])
    assert node.out[0] == (0, 0, 0.0, 0.0)
    assert node.out[1:] == expected(350)
    assert node.health.rejected == {}


def test_a_missing_input_holds_the_step(make_node):
    """Sim time: a step waits while any input at its stamp is missing, a 1 kHz or a 10 Hz one, and the
    message that completes it releases exactly the steps it was holding. A node that stepped on
    without it would compute with a value of the wrong stamp and the run would depend on timing."""
    node = make_node(Toy, sim_time=True)
    send(node, SLOW, 0, b_at(0))
    for j in (1, 2):
        send(node, FAST, j * MS, a_at(j))
    assert len(node.out) == 1  # step 1 needs FAST at 0 ms
    send(node, FAST, 0, a_at(0))
    assert node.out[1:] == expected(3)
    for j in range(3, 116):
        send(node, FAST, j * MS, a_at(j))
    assert node.out[1:] == expected(100)  # step 101 needs SLOW's slot 1 (100 ms)
    send(node, SLOW, SLOW_NS, b_at(1))
    assert node.out[1:] == expected(116)  # up to FAST's newest, 115 ms
    assert node.health.rejected == {}


# --- a node with no inputs says so ----------------------------------------------------------------


def test_a_node_alone_says_warn_waiting_naming_its_inputs_until_it_steps(make_node, clock):
    """issue 33: a node started alone (no producers) said OK with 0 steps and a rate of 0.0. Now WARN,
    waiting, naming the inputs it needs and never heard (sim time: every one; real time: not those with
    a default, which do not hold the step); OK once it has stepped."""
    sim = make_node(Toy, sim_time=True)
    level, _ = diagnostics(sim)
    assert level == WARN and sim.health.message == f"waiting for inputs: {FAST}, {SLOW} (no message yet, 0 steps)"
    send(sim, SLOW, 0, b_at(0))
    diagnostics(sim)
    assert sim.health.message == f"waiting for inputs: {FAST} (no message yet, 0 steps)"
    send(sim, FAST, 0, a_at(0))
    assert sim.steps == 1
    level, values = diagnostics(sim)
    assert (level, sim.health.message, values["steps"]) == (OK, "ok", "1")

    real = make_node(ToyFollower)  # real time, stepped by FAST messages: alone it never ticks
    level, _ = diagnostics(real)
    assert level == WARN and real.health.message == f"waiting for inputs: {FAST} (no message yet, 0 steps)"
