"""Errors the service reports to its callers, each with a kind the interfaces map to a status."""


class GraspdError(Exception):
    """Base of every error caused by what a caller sent or by what the scene shows."""

    kind = "error"


class SceneError(GraspdError):
    """A scene is malformed: names the file, the field and what was expected."""

    kind = "invalid_scene"


class BinNotFoundError(GraspdError):
    """No bin of the requested size could be localized with enough confidence."""

    kind = "bin_not_found"
