"""Errors the service reports to its callers, each with a kind the interfaces map to a status."""

from pydantic import ValidationError


def describe_validation_error(exc: ValidationError) -> str:
    """One line naming each invalid field (`views[0].intrinsics.fx`), what was wrong and,
    for scalars, the value given."""
    problems = []
    for err in exc.errors():
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".")
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
        problems.append(f"{loc or '(top level)'}: {msg}{shown}")
    return "; ".join(problems)


class GraspdError(Exception):
    """Base of every error caused by what a caller sent or by what the scene shows."""

    kind = "error"


class SceneError(GraspdError):
    """A scene is malformed: names the file, the field and what was expected."""

    kind = "invalid_scene"


class BinNotFoundError(GraspdError):
    """No bin of the requested size could be localized with enough confidence."""

    kind = "bin_not_found"
