"""The true motion: a profile's motion source becomes a smooth truth, evaluated at any instant.

* :mod:`~imusim.motion.vehicles`: vehicles, the limits of a run, the start state and a car's
  suspension block;
* :mod:`~imusim.motion.segments`: the segment kinds of a profile and their rules;
* :mod:`~imusim.motion.kinematics`: the :class:`Motion` a path gives (velocity, attitude and
  their derivatives) and the Euler-angle body rate;
* :mod:`~imusim.motion.waypoints`, :mod:`~imusim.motion.waypoint_bounds`: a route through
  points, and the bounds known before it is built;
* :mod:`~imusim.motion.recorded`: a recorded trajectory file, read, checked and fitted;
* :mod:`~imusim.motion.vibration`, :mod:`~imusim.motion.suspension`: what rides on the path;
* :mod:`~imusim.motion.pieces`: the path polynomials (quintic smoothstep ramps) segments become;
* :mod:`~imusim.motion.builder`: the segments walked in order into those pieces;
* :mod:`~imusim.motion.oscillation`: the static platform's coning and sculling in closed form;
* :mod:`~imusim.motion.position`: position, the one integral (Chebyshev collocation);
* :mod:`~imusim.motion.flown`: the :class:`Trajectory` the pieces make, evaluated at any times;
* :mod:`~imusim.motion.trajectory`: ``build_trajectory``, the trajectory that combines them.
"""
