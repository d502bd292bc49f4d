"""The network's training as a job of the loop: Levenberg-Marquardt on the last identification,
in a worker thread, its epochs handed back to the loop as :class:`~stribeck.server.messages.EpochDone`.

The loop thread starts it, drains its progress between blocks and finishes it once the
worker is done; only the loop thread reads its ``progress`` and ``result``."""

from __future__ import annotations

import concurrent.futures as cf
import queue
import threading

from stribeck.core.experiments.identify import IdentificationResult
from stribeck.core.experiments.train import Training, train
from stribeck.server.commands import CommandError
from stribeck.server.messages import EpochDone
from stribeck.server.realtime import set_realtime


class TrainingJob:
    def __init__(self) -> None:
        self._workers = cf.ThreadPoolExecutor(  # started by the loop: leave its real-time class
            max_workers=1, thread_name_prefix="stribeck-train", initializer=set_realtime, initargs=(None,)
        )
        self._future: cf.Future | None = None
        self._epochs: queue.SimpleQueue[EpochDone] = queue.SimpleQueue()  # worker -> loop
        self._cancel = threading.Event()
        self.progress: dict = {"state": "none"}
        """what the state says of it (its ``training``, less ``sse_per_epoch``)"""
        self.result: Training | None = None
        """the last training that finished"""

    @property
    def running(self) -> bool:
        """Started and not yet finished (nor cancelled)."""
        return self._future is not None

    def start(self, identification: IdentificationResult) -> None:
        self._cancel = cancel = threading.Event()
        self._epochs = epochs = queue.SimpleQueue()
        self.progress = {"state": "running", "epoch": 0, "sse": None, "sse_per_epoch": []}

        def on_epoch(epoch: int, sse: float) -> None:  # runs on the worker thread
            if cancel.is_set():
                raise CommandError("training cancelled")
            epochs.put(EpochDone(epoch, sse))

        self._future = self._workers.submit(train, identification, baselines=False, on_epoch=on_epoch)

    def poll(self) -> bool:
        """The epochs done since the last poll into ``progress``; True once the worker is done
        (then :meth:`finish`)."""
        p = self.progress
        while True:
            try:
                e = self._epochs.get_nowait()
            except queue.Empty:
                break
            p = {**p, "epoch": e.epoch, "sse": e.sse, "sse_per_epoch": [*p["sse_per_epoch"], e.sse]}
            self.progress = p
        return self._future.done()

    def finish(self) -> tuple[str, dict]:
        """The worker's result into ``result`` and ``progress``; returns the loop's event for it,
        (kind, detail): ``trained``, or ``train_failed`` (reported, not raised)."""
        fut, self._future = self._future, None
        try:
            self.result = fut.result()
        except Exception as exc:  # reported, not raised
            self.progress = {**self.progress, "state": "failed", "error": str(exc)}
            return "train_failed", {"error": str(exc)}
        lm = self.result.lm
        self.progress = {
            "state": "done",
            "epoch": lm.epochs_run,
            "sse": lm.final_sse,
            "epochs": lm.epochs,
            "final_sse": lm.final_sse,
            "sse_per_epoch": lm.sse_per_epoch,
            "stop_reason": lm.stop_reason,
            "W1": lm.weights.W1.tolist(),
            "W2": lm.weights.W2.tolist(),
        }
        return "trained", {"epochs": lm.epochs, "final_sse": lm.final_sse}

    def cancel(self) -> None:
        """Stop a training that runs (its worker stops at its next epoch); its result is dropped."""
        if self._future is not None and not self._future.done():
            self._cancel.set()
            self.progress = {**self.progress, "state": "cancelled"}
        self._future = None

    def abort(self) -> None:
        """At shutdown, from any thread: the worker stops at its next epoch."""
        self._cancel.set()

    def close(self) -> None:
        self._workers.shutdown(wait=False, cancel_futures=True)
