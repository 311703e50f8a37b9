"""The true motion: a profile's motion source becomes a smooth truth, evaluated at any instant.

* :mod:`~imusim.motion.segments`: vehicles, the start state and the segments of a profile;
* :mod:`~imusim.motion.kinematics`: the :class:`Motion` a path gives (velocity, attitude and
  their derivatives) and the Euler-angle body rate;
* :mod:`~imusim.motion.waypoints`, :mod:`~imusim.motion.waypoint_bounds`: a route through
  points, and the bounds known before it is built;
* :mod:`~imusim.motion.recorded`: a recorded trajectory file, read, checked and fitted;
* :mod:`~imusim.motion.vibration`, :mod:`~imusim.motion.suspension`: what rides on the path;
* :mod:`~imusim.motion.trajectory`: the trajectory that combines them, in windows.
"""
