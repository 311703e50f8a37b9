"""What every layer shares, and nothing else: standard library, numpy and pydantic only.

* :mod:`~imusim.core.messages`: the one-paragraph :class:`ProfileError` and its wording;
* :mod:`~imusim.core.schema`: the field types of a profile's blocks (units in the key names);
* :mod:`~imusim.core.contract`: a dataset's tables, columns, units and conventions;
* :mod:`~imusim.core.timebase`: UTC start, GPS week and seconds, leap seconds;
* :mod:`~imusim.core.streams`: the named random streams of a run;
* :mod:`~imusim.core.userfiles`: reading a file a user named (regular, non-blocking, bounded);
* :mod:`~imusim.core.interrupt`: signals that clean up.
"""
