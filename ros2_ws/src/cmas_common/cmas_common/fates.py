"""The fates of a channel's messages, drawn from seeded random streams (ROS-free, vectorised).

A message offered on an edge of the graph is lost, delayed or duplicated as its channel
(:class:`cmas_common.impairments.ChannelSpec`) and its draws say: the same functions serve a
receiving node, one message at a time (:class:`cmas_common.impairments.EdgeChannel`), and an
offline simulator, a whole stream at once.

**Draws.** Each edge and message kind has its own random stream,
``numpy.random.default_rng(stream_seed(seed, source, target, kind))``, and message ``m`` offered
on it consumes exactly row ``m`` of ``rng.random((n, DRAWS_PER_MESSAGE))``, columns
:data:`LOSS`, :data:`TRANSITION`, :data:`DELAY`, :data:`DUPLICATE`. A vectorised simulator can
thus draw a whole stream at once and get the same fates as a node drawing one row per message.
The fates (:func:`fates`) are vectorised over any leading dimensions (runs, edges); only the
Gilbert–Elliott state is sequential over messages.

**Models** (one message, draws u = row):

- delay ``none``: 0; ``fixed``: ``value``; ``uniform``: ``low + (high - low) u[DELAY]``;
- loss ``none``: never; ``bernoulli``: lost if ``u[LOSS] < p``; ``gilbert_elliott``: a two-state
  Markov chain that starts good before the first message; at each message it first moves (good ->
  bad if ``u[TRANSITION] < p_good_to_bad``, bad -> good if ``u[TRANSITION] < p_bad_to_good``),
  then the message is lost if ``u[LOSS] <`` ``loss_in_good`` or ``loss_in_bad`` of the state it is
  in. The stationary loss rate is (:func:`gilbert_elliott_stationary_loss`)
  ``(p_bad_to_good loss_in_good + p_good_to_bad loss_in_bad) / (p_good_to_bad + p_bad_to_good)``;
- duplication: a delivered message is also delivered a second time if ``u[DUPLICATE] <
  duplicate``. The copy's delay is the delay model's at ``u[DUPLICATE] / duplicate`` (given a
  duplication, that ratio is uniform on [0, 1) and independent of it): with a ``uniform`` delay
  the copy comes at its own time, possibly before the original; with ``none`` or ``fixed`` at the
  same time (applying the same state twice changes nothing but the counts).
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from cmas_common.impairments import ChannelSpec, Delay

__all__ = [
    "DELAY",
    "DRAWS_PER_MESSAGE",
    "DUPLICATE",
    "LOSS",
    "TRANSITION",
    "Fates",
    "bernoulli_loss",
    "delays",
    "draw_stream",
    "fates",
    "gilbert_elliott_loss",
    "gilbert_elliott_stationary_loss",
    "stream_seed",
]

#: Uniform draws one message consumes on its edge's stream, and their columns.
DRAWS_PER_MESSAGE = 4
LOSS, TRANSITION, DELAY, DUPLICATE = range(DRAWS_PER_MESSAGE)


# -- the random streams ------------------------------------------------------------------------------
def stream_seed(seed: int, source: str, target: str, kind: str = "state") -> int:
    """The seed of the edge ``source`` -> ``target``'s stream of ``kind`` messages: a stable hash
    (BLAKE2b of the names, never Python's salted ``hash()``), 63 bits."""
    text = "\x00".join(("cmas-impairments/1", str(int(seed)), str(source), str(target), str(kind)))
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "big") >> 1


def draw_stream(seed: int, source: str, target: str, n: int, kind: str = "state") -> np.ndarray:
    """The draws of the first ``n`` messages of an edge's stream, shape (n, DRAWS_PER_MESSAGE)."""
    return np.random.default_rng(stream_seed(seed, source, target, kind)).random((n, DRAWS_PER_MESSAGE))


# -- fates, vectorised -------------------------------------------------------------------------------
class Fates(NamedTuple):
    """What happens to messages, arrays of the draws' shape without the last axis: ``delivered``
    (not lost), ``delay`` (s; meaningful where delivered), ``duplicated`` (delivered twice),
    ``copy_delay`` (s, the second copy's; meaningful where duplicated), ``bad`` (the
    Gilbert–Elliott state each message met; all False for other models)."""

    delivered: np.ndarray
    delay: np.ndarray
    duplicated: np.ndarray
    copy_delay: np.ndarray
    bad: np.ndarray


def bernoulli_loss(u: np.ndarray, p) -> np.ndarray:
    """Lost messages: ``u < p`` (``p`` broadcast against ``u``)."""
    return np.asarray(u) < p


def gilbert_elliott_loss(
    u_loss, u_transition, p_good_to_bad, p_bad_to_good, loss_in_good, loss_in_bad, bad=False
) -> tuple[np.ndarray, np.ndarray]:
    """Gilbert–Elliott losses of messages along the last axis of ``u_loss`` / ``u_transition``
    (shape (..., n)); the parameters and ``bad`` (the state before the first message) broadcast
    against the leading dimensions. Returns ``(lost, bad)``, each (..., n): ``bad`` is the state
    each message met (its last entry the state to carry on from)."""
    u_loss, u_transition = np.asarray(u_loss, dtype=float), np.asarray(u_transition, dtype=float)
    lead = u_loss.shape[:-1]
    state = np.broadcast_to(np.asarray(bad, dtype=bool), lead).copy()
    p_gb, p_bg = np.broadcast_to(p_good_to_bad, lead), np.broadcast_to(p_bad_to_good, lead)
    l_good, l_bad = np.broadcast_to(loss_in_good, lead), np.broadcast_to(loss_in_bad, lead)
    lost = np.empty(u_loss.shape, dtype=bool)
    states = np.empty(u_loss.shape, dtype=bool)
    for m in range(u_loss.shape[-1]):
        u = u_transition[..., m]
        state = np.where(state, ~(u < p_bg), u < p_gb)
        states[..., m] = state
        lost[..., m] = u_loss[..., m] < np.where(state, l_bad, l_good)
    return lost, states


def gilbert_elliott_stationary_loss(p_good_to_bad, p_bad_to_good, loss_in_good, loss_in_bad):
    """The long-run loss rate of a Gilbert–Elliott channel: the stationary probability of the bad
    state, p_gb / (p_gb + p_bg), weighing the two states' loss rates. A chain that never moves
    (p_gb = p_bg = 0) stays in its start, the good state."""
    p_gb, p_bg = np.asarray(p_good_to_bad, dtype=float), np.asarray(p_bad_to_good, dtype=float)
    total = p_gb + p_bg
    bad = np.divide(p_gb, total, out=np.zeros(np.broadcast(p_gb, p_bg).shape), where=total > 0)
    return (1.0 - bad) * loss_in_good + bad * loss_in_bad


def delays(delay: Delay, u) -> np.ndarray:
    """The delay model's delays (s) at uniform draws ``u``."""
    u = np.asarray(u, dtype=float)
    if delay.model == "fixed":
        return np.full(u.shape, delay.value)
    if delay.model == "uniform":
        return delay.low + (delay.high - delay.low) * u
    return np.zeros(u.shape)


def fates(spec: ChannelSpec, draws, bad=False) -> Fates:
    """The fates of messages from their draws (shape (..., n, DRAWS_PER_MESSAGE): leading
    dimensions runs or edges, then messages in order); ``bad``: the Gilbert–Elliott state before
    the first message (default good)."""
    draws = np.asarray(draws, dtype=float)
    if draws.ndim < 2 or draws.shape[-1] != DRAWS_PER_MESSAGE:
        raise ValueError(f"draws: expected shape (..., n, {DRAWS_PER_MESSAGE}), got {draws.shape}")
    u_loss, u_transition, u_delay, u_duplicate = (draws[..., k] for k in range(DRAWS_PER_MESSAGE))
    loss = spec.loss
    if loss.model == "bernoulli":
        lost, states = bernoulli_loss(u_loss, loss.p), np.zeros(u_loss.shape, dtype=bool)
    elif loss.model == "gilbert_elliott":
        lost, states = gilbert_elliott_loss(
            u_loss, u_transition, loss.p_good_to_bad, loss.p_bad_to_good, loss.loss_in_good, loss.loss_in_bad, bad
        )
    else:
        lost, states = np.zeros(u_loss.shape, dtype=bool), np.broadcast_to(bad, u_loss.shape).copy()
    delivered = ~lost
    duplicated = delivered & (u_duplicate < spec.duplicate)
    copy_u = np.divide(u_duplicate, spec.duplicate, out=np.zeros(u_duplicate.shape), where=duplicated)
    return Fates(delivered, delays(spec.delay, u_delay), duplicated, delays(spec.delay, copy_u), states)
