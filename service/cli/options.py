"""Command-line flags made from a pydantic-settings class, so that a setting is defined once:
its field gives the flag (`--http-port`), the environment variable (`GRASPD_HTTP_PORT`, from
the class's env_prefix), the default and the help text. A flag wins over the variable, the
variable over the default; pydantic validates all three the same way."""

from __future__ import annotations

import argparse
import os
import types
import typing
from pathlib import Path

from pydantic import BaseModel, ValidationError
from pydantic_settings import BaseSettings

S = typing.TypeVar("S", bound=BaseSettings)


class OptionError(ValueError):
    """An invalid flag or environment variable, named with what was wrong."""


def env_name(settings: type[BaseSettings], field: str) -> str:
    """The environment variable of a field."""
    return f"{settings.model_config.get('env_prefix', '')}{field}".upper()


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def add_settings_flags(
    parser: argparse.ArgumentParser, settings: type[BaseSettings], skip: tuple[str, ...] = ()
) -> None:
    """One flag per field of `settings` (nested models and `skip` excepted). Values stay
    strings until `settings_from_flags` validates them, so flags and variables fail alike."""
    for name, field in settings.model_fields.items():
        if name in skip or _is_model(field.annotation):
            continue
        env = env_name(settings, name)
        shown = _shown(field.default)
        text = f"{field.description or name} (env {env}; default {shown})"
        text = text.replace("%", "%%")  # argparse expands % in help: a description's are literal
        if field.annotation is bool:
            parser.add_argument(
                flag_name(name), dest=name, action=argparse.BooleanOptionalAction, help=text
            )
        else:
            parser.add_argument(flag_name(name), dest=name, metavar=_metavar(field), help=text)


def settings_from_flags(settings: type[S], args: argparse.Namespace) -> S:
    """The settings from the flags given, then the environment, then the defaults."""
    given = {
        name: getattr(args, name)
        for name in settings.model_fields
        if getattr(args, name, None) is not None
    }
    try:
        return settings(**given)
    except ValidationError as exc:
        raise OptionError(_describe(settings, exc, given)) from None


def _describe(settings: type[BaseSettings], exc: ValidationError, given: dict) -> str:
    """Each problem named by the flag or the environment variable it came from."""
    problems = []
    for error in exc.errors():
        field = str(error["loc"][0]) if error["loc"] else ""
        env = env_name(settings, field)
        if field in given:
            source = f"{flag_name(field)} {given[field]!r}"
        elif env in os.environ:
            source = f"{env}={os.environ[env]!r}"
        else:
            source = field
        problems.append(f"{source}: {error['msg'].removeprefix('Value error, ')}")
    return "; ".join(problems)


def _is_model(annotation) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def _metavar(field) -> str:
    annotation = field.annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
    if typing.get_origin(annotation) is typing.Literal:
        return "{" + ",".join(str(a) for a in typing.get_args(annotation)) + "}"
    if annotation is Path:
        return "PATH"
    return getattr(annotation, "__name__", "VALUE").upper()


def _shown(default) -> str:
    if default is None:
        return "none"
    if isinstance(default, bool):
        return "on" if default else "off"
    return str(default)
