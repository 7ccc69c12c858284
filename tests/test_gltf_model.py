"""dwskin.gltf.model, the reader's document: pygltflib's object model without importing pygltflib.

The truths: pygltflib's own dataclasses (the table is read off them, tests/gltf_schema.py),
and documents built through them, the way the reader built them before (``_reference``: each
class from its type hints, dataclasses_json's casts, its defaults), compared object by object
on the samples, the Khronos assets, the test characters and mutated JSON.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import random
import typing

import pytest

from dwskin.gltf import model
from dwskin.gltf.container import parse_container
from tests.characters import humanoid
from tests.gltf_schema import pygltflib_schema
from tests.paths import ASSET_FILES, ROOT


def test_the_table_is_pygltflib_s():
    assert model.SCHEMA == pygltflib_schema()


# --------------------------------------------------------------------------- the reference


def _reference(raw: dict):
    """The document as pygltflib's classes build it (the reader's code before dwskin.gltf.model)."""
    import pygltflib

    document = _build(pygltflib.GLTF2, raw)
    for mesh in document.meshes or []:
        for primitive in mesh.primitives or []:
            if primitive.attributes and isinstance(primitive.attributes, dict):
                primitive.attributes = pygltflib.Attributes(**primitive.attributes)
    return document


def _build(cls, data):
    if not isinstance(data, dict):
        return data
    hints = typing.get_type_hints(cls)
    return cls(**{f.name: _decoder(hints[f.name])(data[f.name]) for f in dataclasses.fields(cls) if f.name in data})


def _decoder(hint):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:
        inner = [a for a in args if a is not type(None)]
        return _decoder(inner[0]) if len(inner) == 1 else (lambda v: v)
    if origin is list and args:
        item = _decoder(args[0])
        return lambda v: [item(x) for x in v] if isinstance(v, list) else v
    if dataclasses.is_dataclass(hint):
        return lambda v: _build(hint, v)
    if hint in (int, float, str, bool):
        return lambda v: v if isinstance(v, hint) else hint(v)
    return lambda v: v


def _same(ours, theirs, where="document"):
    """Recursively: the same class names, attributes in the same order, equal values of the same types."""
    if isinstance(theirs, list):
        assert isinstance(ours, list) and len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            _same(a, b, f"{where}[{i}]")
        return
    if dataclasses.is_dataclass(theirs) or type(theirs).__name__ == "Attributes":
        assert type(ours).__name__ == type(theirs).__name__, where
        assert list(vars(ours)) == list(vars(theirs)), where
        for key, value in vars(theirs).items():
            _same(vars(ours)[key], value, f"{where}.{key}")
        return
    assert type(ours) is type(theirs) and ours == theirs, (where, ours, theirs)


def _json_of(path) -> dict:
    raw, _ = parse_container(path.read_bytes(), path, path.name)
    return raw


def _corpus(tmp_path) -> list[dict]:
    files = [ROOT / "samples" / "arm.glb", ROOT / "samples" / "leg.glb", *ASSET_FILES]
    for style in ("mixamo", "vrm", "robot"):
        files.append(humanoid(tmp_path, style, style=style).path)
    return [_json_of(p) for p in files]


def test_documents_are_pygltflib_s(tmp_path):
    docs = _corpus(tmp_path)
    assert len(docs) >= 6
    for raw in docs:
        _same(model.gltf_document(copy.deepcopy(raw)), _reference(copy.deepcopy(raw)))


@pytest.mark.parametrize("path", ASSET_FILES + [ROOT / "samples" / "arm.glb"], ids=lambda p: p.name)
def test_documents_are_what_pygltflib_decodes(path):
    """Against pygltflib's own decoder (``GLTF2.gltf_from_json``, dataclasses_json and all)."""
    import warnings

    import pygltflib

    raw = _json_of(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = pygltflib.GLTF2.gltf_from_json(json.dumps(raw))
    _same(model.gltf_document(raw), reference)


def _mutate(value, rng: random.Random):
    """Change one leaf of the JSON: another type (int ↔ float, number → string or bool), a key dropped, a list emptied."""
    if isinstance(value, dict) and value:
        key = rng.choice(list(value))
        if rng.random() < 0.15:
            return {k: v for k, v in value.items() if k != key}
        return {**value, key: _mutate(value[key], rng)}
    if isinstance(value, list) and value:
        if rng.random() < 0.1:
            return []
        i = rng.randrange(len(value))
        return [*value[:i], _mutate(value[i], rng), *value[i + 1:]]
    return rng.choice([float(value) if isinstance(value, int) and not isinstance(value, bool) else 1,
                       str(value), True, 2.0, 3, [1, 2], {"a": 1}])


def test_mutated_documents_are_pygltflib_s_or_fail_the_same_way(tmp_path):
    """Values of the wrong type are cast, kept or refused exactly as pygltflib's classes do."""
    rng = random.Random(15)
    docs = _corpus(tmp_path)
    outcomes = set()
    for _ in range(400):
        raw = _mutate(rng.choice(docs), rng)
        try:
            theirs = _reference(copy.deepcopy(raw))
        except Exception as exc:  # noqa: BLE001 - the failure itself is compared
            with pytest.raises(type(exc)):
                model.gltf_document(copy.deepcopy(raw))
            outcomes.add("raised")
            continue
        _same(model.gltf_document(copy.deepcopy(raw)), theirs)
        outcomes.add("built")
    assert outcomes == {"built", "raised"}


def test_defaults_are_fresh_objects():
    """A list default is a new list per object, as dataclasses' default_factory makes it."""
    a, b = model.build("Node", {}), model.build("Node", {})
    a.children.append(1)
    assert b.children == [] and a.translation is None
    assert model.build("Material", {}).emissiveFactor == [0.0, 0.0, 0.0]
    assert model.build("GLTF2", {}).asset.version == "2.0"
