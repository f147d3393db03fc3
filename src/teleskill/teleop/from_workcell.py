"""The teleop step and action executor settings of a workcell file (:mod:`teleskill.workcell_config`).

One place maps the workcell's ``[robot]``, ``[vr]`` and ``[limits]`` sections onto
:class:`teleskill.teleop.execute.ExecutorConfig` and :class:`teleskill.teleop.step.TeleopConfig`, so
``teleskill teleop`` and ``teleskill run`` command the arm with the same calibration, dead-man
threshold, workspace limits, TCP offset and joint-speed clamp:

=============================  =====================================================
workcell                       teleop / executor
=============================  =====================================================
``robot.model``                ``ExecutorConfig.robot_model`` (hardware only)
``robot.tcp_offset`` [m]       ``ExecutorConfig.tcp_offset`` (hardware only)
``robot.max_joint_speed``      ``ExecutorConfig.max_joint_speed_rad_s`` [rad/s]
``limits.yaw``                 ``ExecutorConfig.yaw_limits`` (``paper`` / ``code``)
``limits.forward/downward``    ``ExecutorConfig.forward_limits/downward_limits``
``vr`` (calibration, trigger)  ``TeleopConfig.vr`` (the one dead-man threshold)
=============================  =====================================================

On the simulator (``hardware=False``) the arm model and TCP offset stay those of the MuJoCo
workcell (its geometry is built in); everything else applies.
"""

from __future__ import annotations

from dataclasses import replace

from teleskill.teleop.execute import ExecutorConfig, LimitsOverride
from teleskill.teleop.step import TeleopConfig
from teleskill.workcell_config import WorkcellConfig

#: workcell limit key -> :class:`LimitsOverride` field.
_LIMIT_FIELDS = {"x": "x", "y": "y", "z": "z", "alpha_deg": "alpha", "beta_deg": "beta", "gamma_deg": "gamma"}


def limits_override(ranges: dict[str, list[float]]) -> LimitsOverride:
    """A workcell ``[limits.forward]``/``[limits.downward]`` table as a :class:`LimitsOverride`.

    Args:
        ranges: key (``x``, ``y``, ``z`` [m]; ``alpha_deg``, ``beta_deg``, ``gamma_deg`` [deg]) -> ``[lo, hi]``.
    """
    return LimitsOverride(**{_LIMIT_FIELDS[k]: (float(lo), float(hi)) for k, (lo, hi) in ranges.items()})


def executor_config(wcfg: WorkcellConfig, *, hardware: bool = True) -> ExecutorConfig:
    """The :class:`ExecutorConfig` of workcell ``wcfg`` (see the module docstring's table).

    Args:
        wcfg: a loaded (checked) workcell configuration.
        hardware: True for the real arm; False keeps the simulator's arm model and TCP offset.
    """
    cfg = ExecutorConfig(
        max_joint_speed_rad_s=wcfg.robot.max_joint_speed,
        yaw_limits=wcfg.limits.yaw,
        forward_limits=limits_override(wcfg.limits.forward),
        downward_limits=limits_override(wcfg.limits.downward),
    )
    if hardware:
        cfg = replace(cfg, robot_model=wcfg.robot.model, tcp_offset=wcfg.robot.tcp_offset)
    return cfg


def teleop_config(wcfg: WorkcellConfig, *, hardware: bool = True) -> TeleopConfig:
    """The :class:`TeleopConfig` of workcell ``wcfg``: its executor, VR calibration and dead-man threshold.

    Raises:
        ConfigError: a calibration matrix that is not a proper rotation.
    """
    return TeleopConfig(
        executor=executor_config(wcfg, hardware=hardware),
        vr=wcfg.vr,
    )
