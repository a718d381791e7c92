"""Building a leader controller by name: the one place that decides which gain files are accepted.

Used by the leader node, the offline simulator's command line, ``cmas run``'s checks before it
spawns anything and the replay check, so they all refuse the same files for the same reasons.
"""

from __future__ import annotations

from collections.abc import Mapping

from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import load_gainfile, verify
from cmas_leader.kanayama import KanayamaController
from cmas_leader.scheduling_fit import check_scheduling_fit
from cmas_leader.tracking import TrackingController
from cmas_leader.trajectories import Trajectory

CONTROLLERS = ("convex", "kanayama")


class UncertifiedGainsError(ValueError):
    """A gain file marked uncertified, refused unless the caller accepts it (``allow_uncertified``);
    :meth:`message` says so in the caller's terms."""

    def __init__(self, gains_file: str):
        super().__init__(gains_file)
        self.gains_file = gains_file

    def __str__(self) -> str:
        return self.message("pass allow_uncertified")

    def message(self, allow: str) -> str:
        """The refusal, with ``allow`` as the way to run the gains anyway (a command: its option)."""
        return (
            f"{self.gains_file}: the gains are marked uncertified (no certificate of stability); "
            f"{allow} to run them anyway"
        )


def make_controller(
    kind: str,
    gains_file: str | None = None,
    allow_uncertified: bool = False,
    kanayama: Mapping[str, float] | None = None,
    *,
    reference: Trajectory | None = None,
    duration: float | None = None,
    allow_clipping: bool = False,
) -> tuple[TrackingController, list[str]]:
    """The controller ``kind`` ("convex" or "kanayama") and a list of warnings for the log.

    The convex controller's gain file is loaded and verified: a file that fails its integrity or
    certificate checks is refused (``ValueError``); a file marked uncertified (the paper's Appendix
    gains) is refused (:class:`UncertifiedGainsError`) unless ``allow_uncertified``, and then
    accepted with a warning. Given the mission's ``reference`` (over [0, ``duration``]; None: one
    period, or an open path's length), a file whose scheduling box misses the reference's omega_r
    or v_r is refused (:class:`~cmas_leader.scheduling_fit.SchedulingFitError`) unless
    ``allow_clipping``, and then accepted with a warning.
    """
    if kind == "kanayama":
        return KanayamaController(**dict(kanayama or {})), []
    if kind != "convex":
        raise ValueError(f"controller: expected one of {', '.join(CONTROLLERS)}, got {kind!r}")
    if not gains_file:
        raise ValueError("gains_file: the convex controller needs a gain file")
    gain_file = load_gainfile(gains_file)  # raises GainFileError (a ValueError) on a damaged file
    warnings = []
    if not gain_file.certified:
        if not allow_uncertified:
            raise UncertifiedGainsError(gains_file)
        warnings.append(f"{gains_file}: running UNCERTIFIED gains: nothing guarantees this closed loop is stable")
    else:
        report = verify(gain_file)
        if not report.passed:
            raise ValueError(f"{gains_file}: the certificate does not verify:\n{report.render()}")
    if reference is not None:
        warnings += check_scheduling_fit(gain_file.space, reference, duration, gains_file, allow_clipping)
    return ConvexController(gain_file.gain_set()), warnings
