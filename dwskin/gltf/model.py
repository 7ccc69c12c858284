"""The glTF document the reader walks: pygltflib 1.16.5's object model, built without pygltflib.

Why: importing pygltflib (with dataclasses_json and marshmallow, ~50 ms) was a sixth of a small
command; the reader needs only its classes' shape. :data:`SCHEMA` is that shape as data: per
class, each field's default and how a JSON value becomes the field's value, exactly as
pygltflib's dataclasses declare them (``tests/test_gltf_model.py`` reads them off pygltflib and
checks both the table and the documents built from it against pygltflib's). The objects are
plain attribute records named after pygltflib's classes.

A field's decoder: ``"keep"`` (the parsed value as it is), ``("cast", T)`` (a value not already
a T becomes ``T(value)``, as dataclasses_json does: 2.0 → 2 for an int field), ``("class", C)``
(a dict becomes a C), ``("list", decoder)`` (each item of a list). Its default: ``("value", v)``,
``("list",)`` / ``("dict",)`` (a new empty one), ``("copy", values)``, ``("new", C)`` (a C of
defaults), ``("attributes",)`` (empty :class:`Attributes`).
"""

from __future__ import annotations

# the table (python -m tests.gltf_schema prints it from the installed pygltflib)
SCHEMA = \
{'Accessor': (('extensions', ('dict',), 'keep'),
              ('extras', ('dict',), 'keep'),
              ('bufferView', ('value', None), ('cast', 'int')),
              ('byteOffset', ('value', 0), ('cast', 'int')),
              ('componentType', ('value', None), ('cast', 'int')),
              ('normalized', ('value', False), ('cast', 'bool')),
              ('count', ('value', None), ('cast', 'int')),
              ('type', ('value', None), ('cast', 'str')),
              ('sparse', ('value', None), ('class', 'Sparse')),
              ('max', ('list',), ('list', ('cast', 'float'))),
              ('min', ('list',), ('list', ('cast', 'float'))),
              ('name', ('value', None), ('cast', 'str'))),
 'AccessorSparseIndices': (('extensions', ('dict',), 'keep'),
                           ('extras', ('dict',), 'keep'),
                           ('bufferView', ('value', None), ('cast', 'int')),
                           ('byteOffset', ('value', 0), ('cast', 'int')),
                           ('componentType', ('value', None), ('cast', 'int'))),
 'AccessorSparseValues': (('extensions', ('dict',), 'keep'),
                          ('extras', ('dict',), 'keep'),
                          ('bufferView', ('value', None), ('cast', 'int')),
                          ('byteOffset', ('value', 0), ('cast', 'int'))),
 'Animation': (('extensions', ('dict',), 'keep'),
               ('extras', ('dict',), 'keep'),
               ('name', ('value', None), ('cast', 'str')),
               ('channels', ('list',), ('list', ('class', 'AnimationChannel'))),
               ('samplers', ('list',), ('list', ('class', 'AnimationSampler')))),
 'AnimationChannel': (('extensions', ('dict',), 'keep'),
                      ('extras', ('dict',), 'keep'),
                      ('sampler', ('value', None), ('cast', 'int')),
                      ('target', ('value', None), ('class', 'AnimationChannelTarget'))),
 'AnimationChannelTarget': (('extensions', ('dict',), 'keep'),
                            ('extras', ('dict',), 'keep'),
                            ('node', ('value', None), ('cast', 'int')),
                            ('path', ('value', None), ('cast', 'str'))),
 'AnimationSampler': (('extensions', ('dict',), 'keep'),
                      ('extras', ('dict',), 'keep'),
                      ('input', ('value', None), ('cast', 'int')),
                      ('interpolation', ('value', 'LINEAR'), ('cast', 'str')),
                      ('output', ('value', None), ('cast', 'int'))),
 'Asset': (('extensions', ('dict',), 'keep'),
           ('extras', ('dict',), 'keep'),
           ('generator', ('value', 'pygltflib@v1.16.5'), ('cast', 'str')),
           ('copyright', ('value', None), ('cast', 'str')),
           ('version', ('value', '2.0'), ('cast', 'str')),
           ('minVersion', ('value', None), ('cast', 'str'))),
 'Buffer': (('extensions', ('dict',), 'keep'),
            ('extras', ('dict',), 'keep'),
            ('uri', ('value', None), ('cast', 'str')),
            ('byteLength', ('value', None), ('cast', 'int'))),
 'BufferView': (('extensions', ('dict',), 'keep'),
                ('extras', ('dict',), 'keep'),
                ('buffer', ('value', None), ('cast', 'int')),
                ('byteOffset', ('value', 0), ('cast', 'int')),
                ('byteLength', ('value', None), ('cast', 'int')),
                ('byteStride', ('value', None), ('cast', 'int')),
                ('target', ('value', None), ('cast', 'int')),
                ('name', ('value', None), ('cast', 'str'))),
 'Camera': (('extensions', ('dict',), 'keep'),
            ('extras', ('dict',), 'keep'),
            ('perspective', ('value', None), ('class', 'Perspective')),
            ('orthographic', ('value', None), ('class', 'Orthographic')),
            ('type', ('value', None), ('cast', 'str')),
            ('name', ('value', None), ('cast', 'str'))),
 'GLTF2': (('extensions', ('dict',), 'keep'),
           ('extras', ('dict',), 'keep'),
           ('accessors', ('list',), ('list', ('class', 'Accessor'))),
           ('animations', ('list',), ('list', ('class', 'Animation'))),
           ('asset', ('new', 'Asset'), ('class', 'Asset')),
           ('bufferViews', ('list',), ('list', ('class', 'BufferView'))),
           ('buffers', ('list',), ('list', ('class', 'Buffer'))),
           ('cameras', ('list',), ('list', ('class', 'Camera'))),
           ('extensionsUsed', ('list',), ('list', ('cast', 'str'))),
           ('extensionsRequired', ('list',), ('list', ('cast', 'str'))),
           ('images', ('list',), ('list', ('class', 'Image'))),
           ('materials', ('list',), ('list', ('class', 'Material'))),
           ('meshes', ('list',), ('list', ('class', 'Mesh'))),
           ('nodes', ('list',), ('list', ('class', 'Node'))),
           ('samplers', ('list',), ('list', ('class', 'Sampler'))),
           ('scene', ('value', None), ('cast', 'int')),
           ('scenes', ('list',), ('list', ('class', 'Scene'))),
           ('skins', ('list',), ('list', ('class', 'Skin'))),
           ('textures', ('list',), ('list', ('class', 'Texture')))),
 'Image': (('extensions', ('dict',), 'keep'),
           ('extras', ('dict',), 'keep'),
           ('uri', ('value', None), ('cast', 'str')),
           ('mimeType', ('value', None), ('cast', 'str')),
           ('bufferView', ('value', None), ('cast', 'int')),
           ('name', ('value', None), ('cast', 'str'))),
 'Material': (('extensions', ('dict',), 'keep'),
              ('extras', ('dict',), 'keep'),
              ('pbrMetallicRoughness', ('value', None), ('class', 'PbrMetallicRoughness')),
              ('normalTexture', ('value', None), ('class', 'NormalMaterialTexture')),
              ('occlusionTexture', ('value', None), ('class', 'OcclusionTextureInfo')),
              ('emissiveFactor', ('copy', [0.0, 0.0, 0.0]), ('list', ('cast', 'float'))),
              ('emissiveTexture', ('value', None), ('class', 'TextureInfo')),
              ('alphaMode', ('value', 'OPAQUE'), ('cast', 'str')),
              ('alphaCutoff', ('value', None), ('cast', 'float')),
              ('doubleSided', ('value', False), ('cast', 'bool')),
              ('name', ('value', None), ('cast', 'str'))),
 'Mesh': (('extensions', ('dict',), 'keep'),
          ('extras', ('dict',), 'keep'),
          ('primitives', ('list',), ('list', ('class', 'Primitive'))),
          ('weights', ('list',), ('list', ('cast', 'float'))),
          ('name', ('value', None), ('cast', 'str'))),
 'Node': (('extensions', ('dict',), 'keep'),
          ('extras', ('dict',), 'keep'),
          ('mesh', ('value', None), ('cast', 'int')),
          ('skin', ('value', None), ('cast', 'int')),
          ('rotation', ('value', None), ('list', ('cast', 'float'))),
          ('translation', ('value', None), ('list', ('cast', 'float'))),
          ('scale', ('value', None), ('list', ('cast', 'float'))),
          ('children', ('list',), ('list', ('cast', 'int'))),
          ('matrix', ('value', None), ('list', ('cast', 'float'))),
          ('camera', ('value', None), ('cast', 'int')),
          ('name', ('value', None), ('cast', 'str'))),
 'NormalMaterialTexture': (('extensions', ('dict',), 'keep'),
                           ('extras', ('dict',), 'keep'),
                           ('index', ('value', None), ('cast', 'int')),
                           ('texCoord', ('value', None), ('cast', 'int')),
                           ('scale', ('value', 1.0), ('cast', 'float'))),
 'OcclusionTextureInfo': (('extensions', ('dict',), 'keep'),
                          ('extras', ('dict',), 'keep'),
                          ('index', ('value', None), ('cast', 'int')),
                          ('texCoord', ('value', None), ('cast', 'int')),
                          ('strength', ('value', 1.0), ('cast', 'float'))),
 'Orthographic': (('extensions', ('dict',), 'keep'),
                  ('extras', ('dict',), 'keep'),
                  ('xmag', ('value', None), ('cast', 'float')),
                  ('ymag', ('value', None), ('cast', 'float')),
                  ('zfar', ('value', None), ('cast', 'float')),
                  ('znear', ('value', None), ('cast', 'float'))),
 'PbrMetallicRoughness': (('extensions', ('dict',), 'keep'),
                          ('extras', ('dict',), 'keep'),
                          ('baseColorFactor', ('copy', [1.0, 1.0, 1.0, 1.0]), ('list', ('cast', 'float'))),
                          ('metallicFactor', ('value', 1.0), ('cast', 'float')),
                          ('roughnessFactor', ('value', 1.0), ('cast', 'float')),
                          ('baseColorTexture', ('value', None), ('class', 'TextureInfo')),
                          ('metallicRoughnessTexture', ('value', None), ('class', 'TextureInfo'))),
 'Perspective': (('extensions', ('dict',), 'keep'),
                 ('extras', ('dict',), 'keep'),
                 ('aspectRatio', ('value', None), ('cast', 'float')),
                 ('yfov', ('value', None), ('cast', 'float')),
                 ('zfar', ('value', None), ('cast', 'float')),
                 ('znear', ('value', None), ('cast', 'float'))),
 'Primitive': (('extensions', ('dict',), 'keep'),
               ('extras', ('dict',), 'keep'),
               ('attributes', ('attributes',), 'keep'),
               ('indices', ('value', None), ('cast', 'int')),
               ('mode', ('value', 4), ('cast', 'int')),
               ('material', ('value', None), ('cast', 'int')),
               ('targets', ('list',), ('list', 'keep'))),
 'Sampler': (('extensions', ('dict',), 'keep'),
             ('extras', ('dict',), 'keep'),
             ('input', ('value', None), ('cast', 'int')),
             ('interpolation', ('value', None), ('cast', 'str')),
             ('output', ('value', None), ('cast', 'int')),
             ('magFilter', ('value', None), ('cast', 'int')),
             ('minFilter', ('value', None), ('cast', 'int')),
             ('wrapS', ('value', 10497), ('cast', 'int')),
             ('wrapT', ('value', 10497), ('cast', 'int'))),
 'Scene': (('extensions', ('dict',), 'keep'),
           ('extras', ('dict',), 'keep'),
           ('name', ('value', None), ('cast', 'str')),
           ('nodes', ('list',), ('list', ('cast', 'int')))),
 'Skin': (('extensions', ('dict',), 'keep'),
          ('extras', ('dict',), 'keep'),
          ('inverseBindMatrices', ('value', None), ('cast', 'int')),
          ('skeleton', ('value', None), ('cast', 'int')),
          ('joints', ('list',), ('list', ('cast', 'int'))),
          ('name', ('value', None), ('cast', 'str'))),
 'Sparse': (('extensions', ('dict',), 'keep'),
            ('extras', ('dict',), 'keep'),
            ('count', ('value', None), ('cast', 'int')),
            ('indices', ('value', None), ('class', 'AccessorSparseIndices')),
            ('values', ('value', None), ('class', 'AccessorSparseValues'))),
 'Texture': (('extensions', ('dict',), 'keep'),
             ('extras', ('dict',), 'keep'),
             ('sampler', ('value', None), ('cast', 'int')),
             ('source', ('value', None), ('cast', 'int')),
             ('name', ('value', None), ('cast', 'str'))),
 'TextureInfo': (('extensions', ('dict',), 'keep'),
                 ('extras', ('dict',), 'keep'),
                 ('index', ('value', None), ('cast', 'int')),
                 ('texCoord', ('value', 0), ('cast', 'int')))}


class GltfObject:
    """One object of the document: its class's fields as attributes."""

    __slots__ = ("__dict__",)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in vars(self).items())})"


class Attributes:
    """A primitive's attributes: the eight pygltflib names (None when absent), then the file's others, in that order."""

    def __init__(self, POSITION=None, NORMAL=None, TANGENT=None, TEXCOORD_0=None, TEXCOORD_1=None,  # noqa: N803
                 COLOR_0=None, JOINTS_0=None, WEIGHTS_0=None, **others):
        self.POSITION = POSITION
        self.NORMAL = NORMAL
        self.TANGENT = TANGENT
        self.TEXCOORD_0 = TEXCOORD_0
        self.TEXCOORD_1 = TEXCOORD_1
        self.COLOR_0 = COLOR_0
        self.JOINTS_0 = JOINTS_0
        self.WEIGHTS_0 = WEIGHTS_0
        for key, value in others.items():
            setattr(self, key, value)


CLASSES: dict[str, type] = {name: type(name, (GltfObject,), {"__slots__": ()}) for name in SCHEMA}


def _keep(value):
    return value


def _decoder(spec):
    if spec == "keep":
        return _keep
    kind, arg = spec
    if kind == "cast":
        t = {"int": int, "float": float, "str": str, "bool": bool}[arg]
        return lambda v: v if isinstance(v, t) else t(v)
    if kind == "class":
        return lambda v: build(arg, v)
    item = _decoder(arg)
    if item is _keep:
        return lambda v: list(v) if isinstance(v, list) else v
    return lambda v: [item(x) for x in v] if isinstance(v, list) else v


def _default(spec):
    kind = spec[0]
    if kind == "value":
        value = spec[1]
        return lambda: value
    if kind == "list":
        return list
    if kind == "dict":
        return dict
    if kind == "copy":
        values = spec[1]
        return lambda: list(values)
    if kind == "new":
        return lambda: build(spec[1], {})
    return Attributes


_FIELDS: dict[str, list] = {name: [(field, _default(default), _decoder(decoder)) for field, default, decoder in fields]
                            for name, fields in SCHEMA.items()}


def build(name: str, data):
    """A ``name`` object of the parsed JSON ``data`` (a dict; anything else is returned as it is)."""
    if not isinstance(data, dict):
        return data
    obj = CLASSES[name]()
    values = vars(obj)
    for field, default, decode in _FIELDS[name]:
        values[field] = decode(data[field]) if field in data else default()
    return obj


def gltf_document(raw: dict):
    """The document of parsed glTF JSON (``GLTF2``), primitive attributes as :class:`Attributes`."""
    document = build("GLTF2", raw)
    for mesh in document.meshes or []:
        for primitive in mesh.primitives or []:
            if primitive.attributes and isinstance(primitive.attributes, dict):
                primitive.attributes = Attributes(**primitive.attributes)
    return document
