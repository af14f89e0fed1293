"""Views of vsynth-studio: each takes the :class:`app.session.Session` in ``__init__`` and listens to it."""
