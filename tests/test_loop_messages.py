"""What crosses the loop process's pipes: the child's sender batches the loop's blocks, answers
and results into typed messages, and the parent's reader turns them back into the hub's state,
whole, with the slow state members sent once and then named as unchanged."""

import concurrent.futures as cf
import dataclasses
import pickle
from contextlib import contextmanager

import numpy as np
import pytest

from stribeck.core.trace import Trace
from stribeck.server.commands import CommandError
from stribeck.server.hub import Hub
from stribeck.server.loop.process import MAX_SAMPLES_PER_SEND, LoopProcess, _Batcher, _ChildHub
from stribeck.server.messages import LoopAnswer, LoopArtifact, LoopBlock, LoopLateness, StateUpdate
from stribeck.server.state import LoopState


def state(**kw) -> LoopState:
    """A loop state with every field at a plain value, ``kw`` replaced."""
    hints = {"str": "", "float": 0.0, "int": 0, "bool": False}
    base = {f.name: hints.get(str(f.type).split(" ")[0]) for f in dataclasses.fields(LoopState)}
    return LoopState(**{**base, **kw})


def block(n: int, t0: float = 0.0) -> Trace:
    t = t0 + 0.001 * np.arange(n)
    return Trace({"t": t, "omega": np.sin(t)})


@contextmanager
def reader():
    """A LoopProcess never started: its reader's half, fed by hand."""
    lp = LoopProcess(Hub())
    try:
        yield lp
    finally:
        for end in (lp._cmd_w, lp._out_r, *lp._child_ends):
            end.close()


def through_pipe(msg: list) -> list:
    return pickle.loads(pickle.dumps(msg))


def test_slow_state_members_go_once_and_the_reader_rebuilds_the_whole_state():
    hub = _ChildHub()
    batcher = _Batcher(hub)
    captures, history = [{"id": 1}], [0.1, 0.2]
    hub.publish(block(50), state(mode="idle", captures=captures, cycle_rms_history_rps=history))
    first = batcher.take()
    hub.publish(block(50, 0.05), state(mode="track", captures=captures, cycle_rms_history_rps=[0.3]))
    second = batcher.take()
    assert first[0].state.same == ()
    slim = state(mode="track", captures=None, cycle_rms_history_rps=[0.3])
    assert second[0].state == StateUpdate(slim, ("captures",))
    with reader() as lp:
        lp._take(through_pipe(first))
        lp._take(through_pipe(second))
        st = lp.hub.state()
    assert st == state(mode="track", cycle_rms_history_rps=[0.3], captures=[{"id": 1}], blocks_not_shown=0)


def test_blocks_are_merged_in_order_before_an_answer_and_an_unchanged_state_is_not_sent():
    hub = _ChildHub()
    batcher = _Batcher(hub)
    idle = state(mode="idle")
    hub.publish(block(30), idle)
    hub.publish(block(30, 0.03), idle)
    hub.answer(7, True, "applied")
    hub.publish(block(30, 0.06), idle)
    hub.set_artifact("training", {"epochs": 3})
    hub.record_lateness((0.0001, 0.002), (0.0, 0.01))
    msg = batcher.take()
    assert [type(m) for m in msg] == [LoopBlock, LoopAnswer, LoopBlock, LoopArtifact, LoopLateness]
    assert len(msg[0].trace) == 60 and msg[0].state is not None and msg[2].state is None
    assert msg[4] == LoopLateness((0.0001, 0.002), (0.0, 0.01))
    with reader() as lp:
        lp._futures[7] = fut = cf.Future()
        assert lp._take(through_pipe(msg)) is True
        assert fut.result(0) == "applied"
        assert lp.hub.seq == 2 and lp.hub.artifact("training") == {"epochs": 3}
        assert lp.hub.lateness(10)["blocks"] == 2


def test_a_batch_over_the_limit_keeps_the_newest_samples_and_counts_blocks_left_out():
    hub = _ChildHub()
    batcher = _Batcher(hub)
    for k in range(5):
        hub.publish(block(1000, k), state(blocks=k))
    (msg,) = batcher.take()
    assert len(msg.trace) == MAX_SAMPLES_PER_SEND and msg.trace["t"][-1] == block(1000, 4)["t"][-1]
    assert msg.blocks_not_shown == 3 and msg.state.values.blocks == 4


def test_an_error_answer_raises_in_the_caller():
    with reader() as lp:
        lp._futures[1] = fut = cf.Future()
        lp._take(through_pipe([LoopAnswer(1, False, CommandError("no such mode"))]))
        with pytest.raises(CommandError, match="no such mode"):
            fut.result(0)
