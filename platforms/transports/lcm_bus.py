"""One LCM instance with a receive thread; subscriptions decode into typed messages and count what they reject."""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable

import lcm

from qdgrasp.errors import DriverError
from qdgrasp.platforms.transports.network import lcm_url


class LcmBus:
    def __init__(self, url: str, allow_network: bool = False):
        """``url`` gets an explicit ttl=0 (host only) unless ``allow_network``; ``self.url`` is what LCM opened."""
        self.url = lcm_url(url, allow_network)
        self.lc = lcm.LCM(self.url)
        self.rejected: Counter[str] = Counter()  # channel -> messages that failed to decode or validate
        self.received: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self.caught_up = time.monotonic()  # the last moment every message that had arrived was handled
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"lcm:{url}", daemon=True)
        self._subs = []
        self.period = 0.0  # s between receive cycles when sampling (``sample``); 0: every message as it comes

    def subscribe(self, channel: str, lcm_type, callback: Callable) -> None:
        """Decode messages on ``channel`` as ``lcm_type``; malformed or foreign ones are counted, never raised."""

        def handler(_channel, data):
            try:
                msg = lcm_type.decode(data)
                ok = callback(msg)
            except Exception:  # wrong fingerprint, truncated bytes, or a validation failure in the callback
                ok = False
            if ok is False:
                self.rejected[channel] += 1
            else:
                self.received[channel] += 1

        sub = self.lc.subscribe(channel, handler)
        if sub is None:  # LCM could not open its receive socket (it printed why, e.g. "Address already in use")
            raise DriverError(f"LCM {self.url}: cannot receive {channel!r}: the receive socket did not open")
        self._subs.append(sub)

    def publish(self, channel: str, msg) -> None:
        self.lc.publish(channel, msg.encode())
        self.sent[channel] += 1

    def sample(self, period: float) -> LcmBus:
        """Handle at most one message per channel each ``period`` s: LCM itself drops the rest unread, so a listener
        that needs only a recent state (the camera process drawing the arm) costs no CPU per status."""
        for sub in self._subs:
            sub.set_queue_capacity(1)
        self.period = period
        return self

    def start(self) -> LcmBus:
        self._thread.start()
        return self

    def _spin(self) -> None:
        while not self._stop.is_set():
            t = time.monotonic()
            if self.lc.handle_timeout(0) == 0:  # nothing pending at t: all that arrived before t is handled
                self.caught_up = t
                if self.period > 0:
                    self._stop.wait(self.period)
                else:
                    self.lc.handle_timeout(10)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for sub in self._subs:
            self.lc.unsubscribe(sub)
        self._subs.clear()
