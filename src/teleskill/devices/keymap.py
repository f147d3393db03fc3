"""The keyboard device's key bindings as text, importable without the device's numpy/scipy/termios imports
(so ``teleskill teleop --help`` can show them and stay fast)."""

KEY_HELP = """Keyboard teleoperation (no VR):
  space  hold / release the dead-man (the VIVE trigger): the arm moves only while it is held
  w / s  TCP forward / back    (+x / -x, robot base frame)
  a / d  TCP left / right      (+y / -y)
  r / f  TCP up / down         (+z / -z)
  g      grip button (the gripper toggles when it is released)
  1 / 2  trackpad press: forward / downward configuration mode
  m      menu short press: save the episode and reset
  x      menu long press (held 3 s): discard the episode and reset
A key counts as held for a short moment after each press; keep it pressed to keep moving."""
