"""A recorded trajectory as the motion source (``trajectory: {file, format, ...}``).

* :mod:`~imusim.motion.recorded.read`: the file's samples (CSV, Parquet, KITTI, EuRoC), bounded;
* :mod:`~imusim.motion.recorded.bag`: the ground truth of a ROS 2 bag;
* :mod:`~imusim.motion.recorded.euroc`: where a EuRoC folder keeps its ground truth;
* :mod:`~imusim.motion.recorded.checks`: one validation for every format, and its error;
* :mod:`~imusim.motion.recorded.fit`: the quintic smoothing spline that becomes the truth.
"""
