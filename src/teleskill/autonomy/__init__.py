"""The shared-autonomy loop: autonomous execution with human takeover (``run``), robot-initiated help
requests, and the human-gated DAgger rounds of Algorithm 2 (``sap``)."""
