"""teleskill: VR teleoperation, hierarchical skill learning and uncertainty-aware shared autonomy.

Conventions used everywhere in this package:

* lengths in metres, angles in radians (degrees only where a name says ``_deg``), time in seconds;
* quaternions are ``(x, y, z, w)`` (scalar last), as in ``scipy.spatial.transform.Rotation``;
* poses are expressed in the robot base frame unless a name says otherwise;
* the 16-d robot state is ``[q(6) rad, tcp_pos(3) m, tcp_quat_xyzw(4), gripper(1) 0=closed..1=open,
  mode one-hot(2) [forward, downward]]`` and the 9-d action is
  ``[dpos(3) m/s, dquat_xyzw(4), grip(1) +-1, mode_change(1) -1/0/+1]`` (see :mod:`teleskill.spaces`).

Importing the package registers the Gymnasium ids ``teleskill/Pouring-v0``, ``teleskill/PickPlace-v0`` and
``teleskill/MultiSkill-v0`` (:mod:`teleskill.sim.gym_ids`; the environment module and MuJoCo are imported by
``gymnasium.make``).
"""

from teleskill.sim.gym_ids import register_envs as _register_gym_envs

__version__ = "0.1.0"

__all__ = ["__version__"]

_register_gym_envs()
