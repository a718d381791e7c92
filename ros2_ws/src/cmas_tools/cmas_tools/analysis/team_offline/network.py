"""The state messages of a batch through the network (a follower's inbound layer, worked out for
every run before the simulation: the network is open loop)."""

from __future__ import annotations

import numpy as np

from cmas_common.fates import draw_stream, fates
from cmas_common.impairments import RELEASE_TOLERANCE, ChannelSpec, NetworkSpec, silenced
from cmas_tools.analysis.team_offline.model import TeamModel


def state_schedule(
    model: TeamModel, networks: list[NetworkSpec | None], stamps: np.ndarray
) -> tuple[np.ndarray, tuple[list[dict], ...] | None]:
    """(runs, edges, n): the step whose state each edge's receiver holds at each decision (-1:
    none yet), and the edges' statistics.

    The network is open loop: which state a follower holds depends on the messages' fates and
    stamps alone, so it is worked out before the simulation. On an ideal network it is the
    previous step's. Otherwise message m of edge j -> i (the state of step m) gets its fates from
    row m of the edge's stream (:func:`cmas_common.fates.draw_stream`,
    :func:`~cmas_common.fates.fates`, the functions a follower's inbound layer calls), each
    delivered copy the release stamp + delay; the copy is applied at the first decision k > m
    whose time t_k has ``release <= t_k + RELEASE_TOLERANCE`` (the inbound layer's
    :class:`~cmas_common.impairments.ReleaseQueue`), the copies applied at one decision in release
    order (ties: message, then original before copy), the last one held.
    """
    edges, n, runs = model.edges, len(stamps), len(networks)
    ideal = np.broadcast_to(np.arange(-1, n - 1, dtype=np.intp), (runs, len(edges), n))
    if all(net is None for net in networks):
        return ideal, None
    schedule = np.array(ideal)
    stats: list[list[dict]] = [[] for _ in range(runs)]
    due_times = stamps + RELEASE_TOLERANCE
    messages = np.arange(n)
    for e, (source, target) in enumerate(edges):
        # the runs whose channel on this edge is the same share one call of fates()
        groups: dict[tuple[int, ChannelSpec], list[int]] = {}
        for r, net in enumerate(networks):
            if net is not None:
                groups.setdefault((net.seed, net.channel(source, target)), []).append(r)
        for (seed, spec), members in groups.items():
            f = fates(spec, draw_stream(seed, source, target, n))
            quiet = silenced(spec.silence, stamps)  # a silence fault: dropped after the draws, as the inbox does
            delivered, duplicated = f.delivered & ~quiet, f.duplicated & ~quiet
            release = np.stack(
                [
                    np.where(delivered, stamps + f.delay, np.inf),
                    np.where(duplicated, stamps + f.copy_delay, np.inf),
                ],
                axis=-1,
            )  # (n, 2): original, copy
            applied_at = np.maximum(np.searchsorted(due_times, release, side="left"), messages[:, None] + 1)
            applied_at = np.where(np.isfinite(release), applied_at, n)
            held = _held(applied_at, release, n)
            delays = f.delay[delivered]
            p50, p99 = (float(v) for v in np.percentile(delays, [50, 99])) if len(delays) else (None, None)
            entry = {
                "source": source,
                "target": target,
                "kind": "state",
                "offered": n,
                "delivered": int(delivered.sum()),
                "dropped": int((~f.delivered & ~quiet).sum()),
                "duplicated": int(duplicated.sum()),
                "silenced": int(quiet.sum()),
                "delay_p50": p50,
                "delay_p99": p99,
                "applied": int((applied_at < n).sum()),
            }
            for r in members:
                schedule[r, e] = held
                stats[r].append(dict(entry))
    for r, net in enumerate(networks):
        if net is None:  # an ideal run beside impaired ones
            stats[r] = []
    return schedule, tuple(stats)


def _held(applied_at: np.ndarray, release: np.ndarray, n: int) -> np.ndarray:
    """(n,) the message held at each decision, from each copy's decision (n: never) and release,
    both (n messages, copies)."""
    order = np.lexsort((release.ravel(), applied_at.ravel()))  # stable: ties stay message, then copy
    at = applied_at.ravel()[order]
    message = (order // release.shape[1]).astype(np.intp)
    last = np.append(at[1:] != at[:-1], True) & (at < n)  # the last copy applied at each decision
    held = np.full(n, -1, dtype=np.intp)
    held[at[last]] = message[last]
    since = np.maximum.accumulate(np.where(held >= 0, np.arange(n), -1))
    return np.where(since >= 0, held[np.maximum(since, 0)], -1)
