"""One LCM instance with a receive thread; subscriptions decode into typed messages and count what they reject."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable

import lcm

from qdgrasp.platforms.transports.network import lcm_url


class LcmBus:
    def __init__(self, url: str, allow_network: bool = False):
        """``url`` gets an explicit ttl=0 (host only) unless ``allow_network``; ``self.url`` is what LCM opened."""
        self.url = lcm_url(url, allow_network)
        self.lc = lcm.LCM(self.url)
        self.rejected: Counter[str] = Counter()  # channel -> messages that failed to decode or validate
        self.received: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"lcm:{url}", daemon=True)
        self._subs = []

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

        self._subs.append(self.lc.subscribe(channel, handler))

    def publish(self, channel: str, msg) -> None:
        self.lc.publish(channel, msg.encode())
        self.sent[channel] += 1

    def start(self) -> LcmBus:
        self._thread.start()
        return self

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.lc.handle_timeout(10)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for sub in self._subs:
            self.lc.unsubscribe(sub)
        self._subs.clear()
