"""``unable to detect lanes``, said once per stretch of frames without lanes: which frames
and why, and at the end of a run how often each reason came up.

The reasons are the tracker's sanity checks (``lanetorch.lanes.tracker.sanity_check``):
a lane not found, a lane width outside the checkpoint's range, lanes not parallel,
curvatures that disagree.

Example:
    >>> log = FailureLog()
    >>> log.add(0, "a.png", True, "")
    >>> log.add(1, "b.png", False, "missing lane")
    >>> log.add(2, "c.png", False, "missing lane")
    >>> print(log.add(3, "d.png", True, ""))
    unable to detect lanes in frames 1-2 (b.png .. c.png, 2 frames): missing lane (2)
    >>> log.add(4, "e.png", False, "lane width 0.90-1.10 m outside 2.4-4.8 m")
    >>> print(log.close())
    unable to detect lanes in frame 4 (e.png): lane width 0.90-1.10 m outside 2.4-4.8 m
    >>> print(log.summary(5))  # doctest: +NORMALIZE_WHITESPACE
    lanes not detected in 3 of 5 frames (2 stretches): lane not found 2,
    lane width outside the checkpoint's range 1
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

UNABLE = "unable to detect lanes"

# the start of each sanity-check reason -> what it means, for the summary
REASON_KINDS = {
    "missing lane": "lane not found",
    "lane width": "lane width outside the checkpoint's range",
    "lanes not parallel": "lanes not parallel",
    "curvatures disagree": "curvatures disagree",
}


def reason_kind(reason: str) -> str:
    """The kind of a tracker reason, without its numbers (``lane width 0.9-1.1 m outside
    2.4-4.8 m`` -> ``lane width outside the checkpoint's range``)."""
    for prefix, kind in REASON_KINDS.items():
        if reason.startswith(prefix):
            return kind
    return reason or "no reason given"


@dataclass
class _Stretch:
    first: int
    first_name: str
    last: int = -1
    last_name: str = ""
    reasons: dict[str, list] = field(default_factory=dict)  # kind -> [first reason, count]


class FailureLog:
    """Feed frames in order with :meth:`add`; it returns a line when a stretch of frames
    without lanes ends (:meth:`close` ends the last one, e.g. at the end of an input), and
    :meth:`summary` gives the run's reasons."""

    def __init__(self) -> None:
        self._open: _Stretch | None = None
        self.kinds: Counter[str] = Counter()
        self.frames = 0
        self.stretches = 0

    def add(self, index: int, name: str, detected: bool, reason: str) -> str | None:
        """Record frame ``index`` (``name``: its file or source); the line of a stretch it
        ends, or None."""
        if detected:
            return self.close()
        if self._open is None:
            self._open = _Stretch(index, name)
        s = self._open
        s.last, s.last_name = index, name
        kind = reason_kind(reason)
        s.reasons.setdefault(kind, [reason or kind, 0])[1] += 1
        self.kinds[kind] += 1
        self.frames += 1
        return None

    def close(self) -> str | None:
        """End the open stretch, if any, and return its line."""
        s, self._open = self._open, None
        if s is None:
            return None
        self.stretches += 1
        n = s.last - s.first + 1
        where = (f"frame {s.first} ({s.first_name})" if n == 1 else
                 f"frames {s.first}-{s.last} ({s.first_name} .. {s.last_name}, {n} frames)")
        why = ", ".join(text if n == 1 else f"{text} ({count})"
                        for text, count in s.reasons.values())
        return f"{UNABLE} in {where}: {why}"

    def summary(self, total: int) -> str | None:
        """One line: how many of ``total`` frames had no lanes, in how many stretches, and
        how often each kind of reason came up (most frequent first); None if none."""
        if not self.frames:
            return None
        kinds = ", ".join(f"{kind} {n}" for kind, n in self.kinds.most_common())
        plural = "" if self.stretches == 1 else "es"
        return (f"lanes not detected in {self.frames} of {total} frames ({self.stretches} "
                f"stretch{plural}): {kinds}")
