"""Help requests: the robot asks the operator when it stays uncertain (beyond the paper, ThriftyDAgger-style).

The monitor fires once when ``xi_hat`` has stayed above a threshold for longer than a dwell time, and
then stays latched until :meth:`HelpMonitor.acknowledge` (the operator answered) or
:meth:`HelpMonitor.reset` (new episode). The autonomy loop stops the robot and asks the operator.
"""

from __future__ import annotations


class HelpMonitor:
    """Dwell-time threshold on the normalised skill uncertainty.

    Args:
        threshold: ``xi_hat`` level above which time is counted.
        dwell_s: how long ``xi_hat`` must stay above ``threshold`` [s] before a request.
        control_hz: rate of :meth:`update` calls [Hz]; used when ``t`` is not given.
    """

    def __init__(self, threshold: float = 0.5, dwell_s: float = 1.0, control_hz: float = 30.0) -> None:
        if dwell_s < 0.0 or control_hz <= 0.0:
            raise ValueError(f"dwell_s must be >= 0 and control_hz > 0 (got {dwell_s}, {control_hz})")
        self.threshold = float(threshold)
        self.dwell_s = float(dwell_s)
        self.control_hz = float(control_hz)
        self.reset()

    def reset(self) -> None:
        """Forget everything (call at every episode start)."""
        self._above_since: float | None = None
        self._latched = False
        self._ticks = 0

    def acknowledge(self) -> None:
        """The operator answered: clear the latch and restart the dwell timer."""
        self._latched = False
        self._above_since = None

    @property
    def requested(self) -> bool:
        """True while a help request is latched."""
        return self._latched

    def update(self, xi_hat: float, t: float | None = None, threshold: float | None = None) -> bool:
        """Feed one sample.

        Args:
            xi_hat: normalised uncertainty (or running score) of this control tick (NaN counts as above the
                threshold).
            t: time of the sample [s]; defaults to ``ticks / control_hz``.
            threshold: this sample's threshold (a time-varying band); None = the constructor's.

        Returns:
            True while a help request is latched: from the first sample at which ``xi_hat`` has been
            above the threshold for longer than ``dwell_s`` until :meth:`acknowledge` / :meth:`reset`.
        """
        now = self._ticks / self.control_hz if t is None else float(t)
        self._ticks += 1
        if self._latched:
            return True
        if not (xi_hat <= (self.threshold if threshold is None else threshold)):  # above, or NaN
            if self._above_since is None:
                self._above_since = now
            if now - self._above_since > self.dwell_s:
                self._latched = True
        else:
            self._above_since = None
        return self._latched
