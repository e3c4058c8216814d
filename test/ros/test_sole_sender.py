"""ros.sole_sender: one sender's sequence numbers against two interleaved."""
from __future__ import annotations

from robo_teleop.ros.sole_sender import RIVAL_WINDOW_S, SoleSender


def test_one_sender_with_losses_and_a_restart_is_always_heard():
    s = SoleSender()
    numbers = [*range(1, 200), *range(205, 400, 3), *range(1, 100)]   # losses, then a restart
    assert all(s.heard(n, i * 1e-3) for i, n in enumerate(numbers))
    assert not s.rival and s.refused == 0


def test_two_senders_interleaved_are_refused_until_one_goes_quiet():
    s = SoleSender()
    t = 0.0
    heard = []
    for i in range(1, 101):          # two publishers at 1 kHz each, numbered alike
        for n in (i + 50, i):
            t += 5e-4
            heard.append(s.heard(n, t))
    assert s.rival and heard[-1] is False and heard.count(False) > 190
    # the other one stops: refused until the fall-backs are a window old, then heard
    quiet = [s.heard(n, t + k * 1e-3) for k, n in enumerate(range(151, 1000))]
    assert quiet[0] is False and quiet[-1] is True
    first = quiet.index(True)
    assert abs(first * 1e-3 - RIVAL_WINDOW_S) < 0.01
    assert all(quiet[first:])


def test_a_message_without_a_sequence_number_changes_nothing():
    s = SoleSender()
    assert s.heard(None, 0.0) and s.heard(5, 0.001) and s.heard(None, 0.002)
    assert s.heard(6, 0.003) and not s.rival
