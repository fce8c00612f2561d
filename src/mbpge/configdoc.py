"""Help text for configs, from the attribute docstrings of their dataclass fields."""

from __future__ import annotations

import dataclasses

import docstring_parser


def field_docs(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass and its bases: the string literal under each field,
    read by ``docstring_parser.parse_from_object`` (one class at a time, so bases are walked)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            for p in docstring_parser.parse_from_object(klass).params:
                docs[p.arg_name] = " ".join((p.description or "").split())
    return docs


def config_help(cls: type, prefix: str = "", default: object | None = None) -> list[str]:
    """One line per field, ``key = value: doc``, nested configs as dotted keys; the values are
    those of ``default`` (an instance of ``cls``; None: the class's own defaults)."""
    lines = []
    docs = field_docs(cls)
    default = cls() if default is None else default
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            lines += config_help(type(value), f"{prefix}{f.name}.", value)
        else:
            lines.append(f"  {prefix}{f.name} = {value!r}: {docs.get(f.name, '')}")
    return lines
