"""Command-line options derived from the config dataclasses: a hyperparameter's name, type, default and meaning
have one home, the dataclass field and the ``Attributes:`` entry of its class docstring.

:func:`add_config_options` adds one option per field of a config class to an
``argparse`` parser (``--gae-lambda`` for ``gae_lambda``, or the field's
``metadata["flag"]``; the option's help is the field's docstring entry, its
default and whether ``--resume`` may change it); :func:`given` reads back the
fields that were given on the command line, converted to the field's type, for
``cls().replace(**given(...))``.  The dataclass's own ``__post_init__`` then
validates the values, as for every other way of building a config.

Field metadata understood (:func:`option`):

* ``flag``: the option's name where it is not ``--`` + the field's name with dashes;
* ``choices``: the allowed values;
* ``metavar``: the value's name in the help (a tuple: one per value) where the field's own would not say it;
* ``resume``: True where ``xt28-train --resume`` may change the field of a running run
  (the others are fixed at the run's creation).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import types
import typing
from typing import Any


def option(default: Any, *, flag: str | None = None, choices: tuple | None = None, resume: bool = False,
           metavar: str | tuple[str, ...] | None = None):
    """A dataclass field with the metadata :func:`add_config_options` reads (see the module docstring)."""
    metadata = {k: v for k, v in dict(flag=flag, choices=choices, resume=resume or None, metavar=metavar).items()
                if v is not None}
    return dataclasses.field(default=default, metadata=metadata)


def attribute_docs(cls: type) -> dict[str, str]:
    """The ``Attributes:`` entries of a class docstring (Google style), one line of text per field name."""
    docs: dict[str, str] = {}
    lines = (cls.__doc__ or "").expandtabs().splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return docs
    indent, name = None, None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:
            break  # the section ended
        m = re.match(r"(\w+)(?: \([^)]*\))?:\s*(.*)", line.strip())
        if width == indent and m:
            name = m.group(1)
            docs[name] = m.group(2)
        elif name is not None:
            docs[name] += " " + line.strip()
    return docs


def _parse_type(hint) -> tuple[type, Any]:
    """(element type, argparse nargs or None) of a field's type hint (``X | None`` read as ``X``)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return args[0], "+"
        return args[0], len(args)
    return hint, None


def _dest(cls: type, name: str) -> str:
    return f"config.{cls.__name__}.{name}"


def add_config_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, *, prefix: str = "",
                       resume_help: bool = False) -> None:
    """One option per field of the dataclass ``cls``: ``--`` + ``prefix`` + the field's name.

    Options default to "not given" (:func:`given` returns only what was given); the help shows the field's
    default.  ``resume_help`` says for each field whether ``--resume`` may change it (``metadata["resume"]``)
    or it is fixed at the run's creation.
    """
    docs = attribute_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        flag = f.metadata.get("flag") or "--" + (prefix + f.name).replace("_", "-")
        kind, nargs = _parse_type(hints[f.name])
        default = f.default
        text = docs.get(f.name, "").rstrip(".")
        if default is not None and not isinstance(default, bool):
            shown = " ".join(str(v) for v in default) if isinstance(default, tuple) else default
            text += f" (default {shown})"
        if resume_help:
            text += "; may change on --resume" if f.metadata.get("resume") else "; fixed at the run's creation"
        text = text.replace("%", "%%")
        kwargs: dict[str, Any] = dict(dest=_dest(cls, f.name), default=None, help=text)
        if kind is bool:
            kwargs["action"] = "store_true" if default is False else argparse.BooleanOptionalAction
        else:
            kwargs["type"] = kind
            choices = f.metadata.get("choices")
            if nargs is not None:
                kwargs["nargs"] = nargs
            if choices is not None:
                kwargs["choices"] = list(choices)  # argparse shows them in place of a metavar
            elif f.metadata.get("metavar") is not None:
                kwargs["metavar"] = f.metadata["metavar"]
            elif isinstance(nargs, int):
                kwargs["metavar"] = tuple(f"{f.name[0].upper()}{i + 1}" for i in range(nargs))
            else:
                kwargs["metavar"] = "N" if nargs is not None else f.name.upper()
        parser.add_argument(flag, **kwargs)


def given(args: argparse.Namespace, cls: type, *, resume: bool | None = None) -> dict[str, Any]:
    """The fields of ``cls`` given on the command line (tuples for sequences); ``resume``: only the fields that
    ``--resume`` may change (True), only those it may not (False), or all (None)."""
    values = vars(args)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        value = values.get(_dest(cls, f.name))
        if value is None:
            continue  # not given
        if resume is not None and bool(f.metadata.get("resume")) != resume:
            continue
        out[f.name] = tuple(value) if isinstance(value, list) else value
    return out
