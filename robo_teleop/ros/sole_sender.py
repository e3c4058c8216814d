"""Whether a stream that must have one sender has two: from the DDS sequence numbers.

The controller's force drives the operator's hand: it must come from one node. A second
graph on the same ROS domain (someone else's session, a test left running) would interleave
its force with ours, and DDS would deliver both; master_device refuses it (slave_sim, for
its part, holds on a second commander of the arm). Counting the publishers would not do:
a killed node's publisher can stay listed for seconds after its respawn came (seen with
master_device's pose). Jazzy's message info carries no publisher id, but each publisher
numbers what it sends: one sender's numbers only rise (a gap is a loss), a sender that
restarts begins again once, and two senders interleaved fall back again and again. So a
fall-back is a new sender; ``RIVAL_FALLBACKS`` of them within ``RIVAL_WINDOW_S`` are two
at once, and the stream is refused until none has come for that long. A dead publisher DDS
still lists (its lease not yet expired) sends nothing and is no rival.
"""
from __future__ import annotations

from collections import deque

#: Fall-backs of the sequence numbers within RIVAL_WINDOW_S that mean two senders at once
#: (a restarted sender makes one).
RIVAL_FALLBACKS = 2
RIVAL_WINDOW_S = 0.5


class SoleSender:
    """The senders of one stream, judged message by message.

    >>> s = SoleSender()
    >>> [s.heard(n, t) for n, t in ((1, 0.0), (2, 0.001), (1, 0.002), (3, 0.003), (2, 0.004))]
    [True, True, True, True, False]
    """

    def __init__(self, *, window_s: float = RIVAL_WINDOW_S,
                 fallbacks: int = RIVAL_FALLBACKS) -> None:
        self.window_s, self.fallbacks = window_s, fallbacks
        self._last: int | None = None
        self._fallen: deque[float] = deque()
        self.refused = 0            # messages refused while two senders were heard

    def heard(self, sequence: int | None, now: float) -> bool:
        """Take a message's ``publication_sequence_number`` at ``now`` (s): whether the
        stream has one sender (use the message) or two (refuse it)."""
        if sequence is not None:
            if self._last is not None and sequence <= self._last:
                self._fallen.append(now)
            self._last = sequence
        while self._fallen and now - self._fallen[0] > self.window_s:
            self._fallen.popleft()
        if len(self._fallen) >= self.fallbacks:
            self.refused += 1
            return False
        return True

    @property
    def rival(self) -> bool:
        """Whether two senders were heard within the window (as of the last message)."""
        return len(self._fallen) >= self.fallbacks
