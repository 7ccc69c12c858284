"""pygltflib's document model, read off its dataclasses: the truth ``dwskin.gltf.model.SCHEMA`` is checked against.

``python -m tests.gltf_schema`` prints it in SCHEMA's form (to paste when pygltflib changes).
"""

from __future__ import annotations

import dataclasses
import typing


def _decoder(hint):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:
        inner = [a for a in args if a is not type(None)]
        return _decoder(inner[0]) if len(inner) == 1 else "keep"
    if origin is list and args:
        return ("list", _decoder(args[0]))
    if dataclasses.is_dataclass(hint):
        return ("class", hint.__name__)
    if hint in (int, float, str, bool):
        return ("cast", hint.__name__)
    return "keep"


def _default(field):
    import pygltflib

    if field.default is not dataclasses.MISSING:
        assert field.default is None or isinstance(field.default, (int, float, str, bool)), field
        return ("value", field.default)
    factory = field.default_factory
    if factory in (list, dict):
        return (factory.__name__,)
    if factory is pygltflib.Attributes:
        return ("attributes",)
    if dataclasses.is_dataclass(factory):
        return ("new", factory.__name__)
    value = factory()
    assert isinstance(value, list) and all(isinstance(x, (int, float)) for x in value), field
    return ("copy", value)


def pygltflib_schema() -> dict:
    """{class name: ((field, default, decoder), ...)} of every class reachable from ``pygltflib.GLTF2``."""
    import pygltflib

    schema: dict = {}
    todo = [pygltflib.GLTF2]
    while todo:
        cls = todo.pop()
        if cls.__name__ in schema:
            continue
        hints = typing.get_type_hints(cls)
        fields = tuple((f.name, _default(f), _decoder(hints[f.name])) for f in dataclasses.fields(cls))
        schema[cls.__name__] = fields
        for f in dataclasses.fields(cls):
            for t in _classes(hints[f.name]):
                todo.append(t)
            if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory):
                todo.append(f.default_factory)
    return dict(sorted(schema.items()))


def _classes(hint):
    if dataclasses.is_dataclass(hint):
        yield hint
    for arg in typing.get_args(hint):
        yield from _classes(arg)


if __name__ == "__main__":
    import pprint

    pprint.pprint(pygltflib_schema(), width=118, sort_dicts=False)
