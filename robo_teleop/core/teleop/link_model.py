"""A one-way network link between the sites: delay, jitter, random loss and loss bursts.

:class:`LinkModel` decides, for each message that enters the link at time ``t`` (s), when
it leaves (its due time, s) or that it is lost (None). Everything random comes from
``seed``, so a run can be repeated: the loss and the delay are each a realisation on the
link's own time axis (seconds since the first message), drawn from a stream of their own.
The same seed gives the same lost periods and the same delay curve, whatever the message
rate; changing the jitter does not change which messages are lost.

**Delay and jitter.** Each message is delayed by ``delay_s + x``, with ``x`` in
``[-jitter_s, +jitter_s]`` and uniformly distributed over it (netem's ``delay D J``).
With ``reorder`` each message draws ``x`` on its own, so at 1 kHz a message may overtake
the one before it. Without (the default) ``x`` is a path in time: it moves at
:data:`JITTER_SLOPE` (0.5 ms per ms) between the bounds, reflects off them and turns at
random (a Poisson process, on average once per traverse of the range, at most every
:data:`MIN_TURN_MEAN_S`). Its time spread is uniform all the same, so the mean delay is
``delay_s`` and the standard deviation ``jitter_s / sqrt(3)``; and because the delay
never changes faster than time passes, the due times rise with the entry times: no
message overtakes another, and none waits behind its predecessor. (Clamping each i.i.d.
delay to the one before, as a FIFO queue on netem does, would instead push a 1 kHz
stream's delay up to near ``delay_s + jitter_s`` and leave almost no jitter.)
``jitter_s`` may not exceed ``delay_s``: a delay cannot be negative.

**Loss.** The simple Gilbert model, the Gilbert-Elliott two-state chain with no loss in
the good state and total loss in the bad one, in continuous time: the link stays in the
bad state for an exponential time of mean ``burst_s`` and in the good state for one of
mean ``burst_s * (1 - loss) / loss``, so it is bad ``loss`` of the time and a message
entering at a random moment is lost with probability ``loss``. Its rates are
``1/burst_s`` (bad to good) and ``loss / (burst_s (1 - loss))`` (good to bad); sampled
every ``h`` seconds (a 1 kHz stream: ``h`` = 1 ms) it is the discrete chain of
:func:`gilbert_elliott_transitions`: with ``lam = 1 / (burst_s (1 - loss))``,

    p (good -> bad) = loss (1 - exp(-lam h)),   r (bad -> good) = (1 - loss) (1 - exp(-lam h))

so a burst lasts ``1/r`` messages on average (``~burst_s / h``; 20.6 messages for
``loss`` 0.1, ``burst_s`` 20 ms at 1 kHz). ``burst_s`` 0 is independent loss (each
message lost with probability ``loss``); ``loss`` 0 loses nothing, 1 everything.

Times before the latest one given are taken as the latest (the chains do not go back).

>>> link = LinkModel(delay_s=0.05, jitter_s=0.005, loss=0.1, burst_s=0.02, seed=7)
>>> dues = [link.admit(k * 1e-3) for k in range(10_000)]
>>> kept = [(k * 1e-3, d) for k, d in enumerate(dues) if d is not None]
>>> all(0.045 <= d - t <= 0.055 for t, d in kept)
True
>>> all(a[1] < b[1] for a, b in zip(kept, kept[1:]))     # no reordering
True
>>> link.dropped == 10_000 - len(kept), 0.05 < link.dropped / link.admitted < 0.15
(True, True)
>>> LinkModel(delay_s=0.0, jitter_s=0.001)
Traceback (most recent call last):
...
ValueError: jitter_s (0.001) must not exceed delay_s (0.0): a delay cannot be negative
"""
from __future__ import annotations

import math
import random

__all__ = ['JITTER_SLOPE', 'MIN_TURN_MEAN_S', 'LinkModel', 'gilbert_elliott_transitions']

#: How fast the jitter path moves without reordering (s of delay per s): under 1, so due
#: times keep their order; a 1 kHz stream leaves the link 0.5 to 1.5 ms apart.
JITTER_SLOPE = 0.5
#: The shortest mean time (s) between random turns of the jitter path (a small jitter
#: then just bounces between its bounds, at no cost per turn).
MIN_TURN_MEAN_S = 0.01
#: After an idle gap of this many mean cycles of a chain, its state is drawn afresh from
#: its stationary distribution (exact in distribution) instead of stepped through.
_IDLE_CYCLES = 1000
_LOSS_STREAM, _DELAY_STREAM = 0, 1


def gilbert_elliott_transitions(loss: float, burst_s: float, step_s: float
                                ) -> tuple[float, float]:
    """``(p, r)``: the probabilities that the loss chain goes good -> bad and bad -> good
    over ``step_s`` (s), for a lost fraction ``loss`` (0-1) and a mean burst of
    ``burst_s`` (s). ``burst_s`` 0 is independent loss: ``(loss, 1 - loss)``.

    >>> p, r = gilbert_elliott_transitions(0.1, 0.02, 0.001)
    >>> round(p, 5), round(r, 5), round(1 / r, 1), round(p / (p + r), 3)
    (0.0054, 0.04864, 20.6, 0.1)
    """
    loss, burst_s = _check_loss(loss), _non_negative(burst_s, 'burst_s')
    step_s = _non_negative(step_s, 'step_s')
    if loss in (0.0, 1.0) or burst_s == 0.0:
        return loss, 1.0 - loss
    settle = -math.expm1(-step_s / (burst_s * (1.0 - loss)))
    return loss * settle, (1.0 - loss) * settle


def _non_negative(value, name: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f'{name} must be a number, got {value!r}')
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
    return x


def _check_loss(loss) -> float:
    x = _non_negative(loss, 'loss')
    if x > 1.0:
        raise ValueError(f'loss must be within [0, 1], got {loss!r}')
    return x


class LinkModel:
    """One direction of the link: ``admit(t)`` -> the due time (s), or None if lost.

    ``delay_s`` (s, >= 0), ``jitter_s`` (s, 0 to ``delay_s``: the half-width of the
    uniform spread), ``loss`` (0-1, the fraction lost), ``burst_s`` (s, >= 0, the mean
    length of a loss burst; 0: independent loss), ``seed`` (int >= 0), ``reorder``
    (messages may overtake one another). Counters: :attr:`admitted`, :attr:`dropped`,
    :attr:`bursts` (runs of consecutive lost messages). See the module docstring.
    """

    def __init__(self, delay_s: float, jitter_s: float = 0.0, loss: float = 0.0,
                 burst_s: float = 0.0, seed: int = 0, reorder: bool = False) -> None:
        self.delay_s = _non_negative(delay_s, 'delay_s')
        self.jitter_s = _non_negative(jitter_s, 'jitter_s')
        if self.jitter_s > self.delay_s:
            raise ValueError(f'jitter_s ({jitter_s}) must not exceed delay_s ({delay_s}): '
                             'a delay cannot be negative')
        self.burst_s = _non_negative(burst_s, 'burst_s')
        self.loss = _check_loss(loss)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f'seed must be an int >= 0, got {seed!r}')
        if not isinstance(reorder, bool):
            raise ValueError(f'reorder must be a bool, got {reorder!r}')
        self.seed, self.reorder = seed, reorder
        self._loss_rng = random.Random(seed * 4 + _LOSS_STREAM)
        self._delay_rng = random.Random(seed * 4 + _DELAY_STREAM)
        self.admitted = 0
        self.dropped = 0
        self.bursts = 0
        self._last_lost = False
        self._t0: float | None = None      # link time is t - t0
        self._tau = 0.0                    # the latest link time given
        self._last_due = -math.inf
        # The loss chain: its state and the link time it next changes.
        self._bad_mean = self.burst_s
        self._good_mean = (self.burst_s * (1.0 - self.loss) / self.loss
                           if 0.0 < self.loss < 1.0 else math.inf)
        self._bad = False
        self._switch = math.inf
        # The jitter path (no reordering): position in [-j, j], direction, next turn.
        self._turn_mean = max(2.0 * self.jitter_s / JITTER_SLOPE, MIN_TURN_MEAN_S)
        self._x = 0.0
        self._dir = 1.0
        self._x_tau = 0.0                  # link time of _x
        self._turn = math.inf

    # -- the public step -------------------------------------------------------------
    def admit(self, t: float) -> float | None:
        """The time (s, on ``t``'s clock) the message entering at ``t`` leaves the link,
        or None when it is lost. No validation beyond the first call (the hot path)."""
        if self._t0 is None:
            t = float(t)
            if not math.isfinite(t):
                raise ValueError(f't must be finite, got {t!r}')
            self._t0 = t
            self._start()
        tau = t - self._t0
        if tau < self._tau:
            tau, t = self._tau, self._tau + self._t0
        self._tau = tau
        self.admitted += 1
        if self._lost(tau):
            self.dropped += 1
            if not self._last_lost:
                self.bursts += 1
            self._last_lost = True
            return None
        self._last_lost = False
        due = t + self.delay_s + self._jitter(tau)
        if not self.reorder:
            due = max(due, self._last_due)
            self._last_due = due
        return due

    # -- loss ------------------------------------------------------------------------
    def _start(self) -> None:
        if 0.0 < self.loss < 1.0 and self.burst_s > 0.0:
            self._draw_loss_state(0.0)
        if self.jitter_s > 0.0 and not self.reorder:
            self._draw_jitter_state(0.0)

    def _draw_loss_state(self, tau: float) -> None:
        # Stationary: bad with probability loss, for an exponential (memoryless) residual.
        rng = self._loss_rng
        self._bad = rng.random() < self.loss
        mean = self._bad_mean if self._bad else self._good_mean
        self._switch = tau + rng.expovariate(1.0 / mean)

    def _lost(self, tau: float) -> bool:
        loss = self.loss
        if loss == 0.0:
            return False
        if loss == 1.0:
            return True
        if self.burst_s == 0.0:
            return self._loss_rng.random() < loss
        if tau >= self._switch:
            if tau - self._switch > _IDLE_CYCLES * (self._bad_mean + self._good_mean):
                self._draw_loss_state(tau)
            rng = self._loss_rng
            while tau >= self._switch:
                self._bad = not self._bad
                mean = self._bad_mean if self._bad else self._good_mean
                self._switch += rng.expovariate(1.0 / mean)
        return self._bad

    # -- jitter ----------------------------------------------------------------------
    def _draw_jitter_state(self, tau: float) -> None:
        rng = self._delay_rng
        self._x = rng.uniform(-self.jitter_s, self.jitter_s)
        self._dir = 1.0 if rng.random() < 0.5 else -1.0
        self._x_tau = tau
        self._turn = tau + rng.expovariate(1.0 / self._turn_mean)

    def _jitter(self, tau: float) -> float:
        j = self.jitter_s
        if j == 0.0:
            return 0.0
        if self.reorder:
            return self._delay_rng.uniform(-j, j)
        if tau >= self._turn:
            if tau - self._turn > _IDLE_CYCLES * self._turn_mean:
                self._draw_jitter_state(tau)
            rng = self._delay_rng
            while tau >= self._turn:
                self._move(self._turn)
                self._dir = -self._dir
                self._turn += rng.expovariate(1.0 / self._turn_mean)
        self._move(tau)
        return self._x

    def _move(self, tau: float) -> None:
        # Along the path from _x_tau to tau at JITTER_SLOPE, reflected at +-j: unfolded,
        # the path is periodic in 4j; the second half of a period runs the other way.
        j = self.jitter_s
        z = (self._x + j + self._dir * JITTER_SLOPE * (tau - self._x_tau)) % (4.0 * j)
        if z <= 2.0 * j:
            self._x = z - j
        else:
            self._x = 3.0 * j - z
            self._dir = -self._dir
        self._x_tau = tau
