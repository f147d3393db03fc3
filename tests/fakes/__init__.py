"""Fakes of hardware libraries at their API boundary (ur_rtde, OpenVR) and a fake Robotiq URCap server.

Tests install the fake modules with ``monkeypatch.setitem(sys.modules, "rtde_control", ...)`` so the
drivers' lazy imports pick them up exactly as they would pick up the real packages.
"""
