"""A profile: the YAML a user writes, validated into one model that composes the motion source
with one block per registered sensor.

* :mod:`~imusim.profile.model`: the :class:`Profile` model, its rules and its resolved form;
* :mod:`~imusim.profile.shipped`: the shipped profiles (``trajectories/``), found by name.
"""
