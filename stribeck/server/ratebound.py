"""A bound on each client's command rate (a token bucket per client), so that a runaway script
gets refused, with how long to wait, while the loop and the other clients go on."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

COMMANDS_PER_S = 200.0
"""each client's sustained command rate, by default [1/s]"""
BURST_S = 0.5
"""a client may send this long's worth of commands at once after a pause [s]"""
COMMAND_BURST = COMMANDS_PER_S * BURST_S
IDLE_FORGET_S = 60.0
"""a client's bucket is forgotten after this long without a command [s]"""


@dataclass
class Bucket:
    """Tokens refilled at ``rate_per_s`` up to ``burst``; one per command."""

    rate_per_s: float = COMMANDS_PER_S
    burst: float = COMMAND_BURST
    tokens: float = COMMAND_BURST
    t_s: float = field(default_factory=time.monotonic)

    def take(self, now_s: float) -> float:
        """0 where the command may go (a token taken), else how long until one may [s]."""
        self.tokens = min(self.burst, self.tokens + (now_s - self.t_s) * self.rate_per_s)
        self.t_s = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return 0.0
        return (1.0 - self.tokens) / self.rate_per_s


class RateBound:
    """The buckets of many clients, by key (an address and the token it offered, a Foxglove
    client), for threads and tasks."""

    def __init__(self, rate_per_s: float = COMMANDS_PER_S) -> None:
        self.rate_per_s, self.burst = rate_per_s, max(1.0, rate_per_s * BURST_S)
        self._buckets: dict[object, Bucket] = {}
        self._lock = threading.Lock()
        self.refused = 0
        """commands refused so far"""

    def wait_s(self, key: object) -> float:
        """0 where ``key``'s command may go now, else the seconds it must wait."""
        now = time.monotonic()
        with self._lock:
            bucket = self._buckets.get(key)
            if bucket is None:
                self._forget_idle(now)
                bucket = self._buckets[key] = Bucket(self.rate_per_s, self.burst, self.burst, now)
            wait = bucket.take(now)
            self.refused += wait > 0
        return wait

    def _forget_idle(self, now_s: float) -> None:
        idle = [k for k, b in self._buckets.items() if now_s - b.t_s > IDLE_FORGET_S]
        for k in idle:
            del self._buckets[k]

    def refusal(self, wait_s: float) -> str:
        return f"more than {self.rate_per_s:g} commands/s from this client; try again in {wait_s:.3f} s"
