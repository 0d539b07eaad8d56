"""The six joints' names, the three joint kinds that share gains, and a gain set's three gains."""

JOINT_KINDS = ("hip", "knee", "ankle")
JOINT_NAMES = ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
GAIN_NAMES = ("kp", "ki", "kd")
