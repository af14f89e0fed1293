"""vsynth-studio: the Qt research GUI over the vsynth engine (see docs/app.md)."""

__all__ = ["APPLICATION", "ORGANISATION"]

ORGANISATION = "vsynth"
APPLICATION = "vsynth-studio"
