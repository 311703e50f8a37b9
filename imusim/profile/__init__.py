"""A profile: the YAML a user writes, validated into one model that composes the motion source
with one block per registered sensor.

* :mod:`~imusim.profile.model`: the :class:`Profile` model, its rules and its resolved form;
* :mod:`~imusim.profile.read`: reading YAML text and files into a :class:`Profile`, bounded, and
  the wording of what is wrong (:func:`load_profile`, :func:`profile_from_text`,
  :func:`profile_from_dict`);
* :mod:`~imusim.profile.shipped`: the shipped profiles (``trajectories/``), found by name.

``from imusim.profile import load_profile, Profile, ProfileError`` is the short path for users;
the names are imported on first use, so that ``imusim.profile.shipped`` stays cheap to import.
"""

from ..core.lazy import lazy_exports as _lazy_exports

__all__ = ["Profile", "ProfileError", "load_profile", "profile_from_dict", "profile_from_text"]

#: The public names and the submodule each comes from, imported when first asked for.
_LAZY = {
    "Profile": "model",
    "ProfileError": "model",
    "load_profile": "read",
    "profile_from_dict": "read",
    "profile_from_text": "read",
}
__getattr__, __dir__ = _lazy_exports(__name__, _LAZY)
