"""glTF 2.0 in and out: one container/accessor layer shared by the reader and every writer.

``container`` (GLB chunks, JSON, buffers, images: bytes), ``accessors`` (decode and encode,
bufferViews, alignment), ``read`` (a file to `dwskin.asset.Asset`, once), ``write`` (frame
meshes, the baked morph-target file) and ``copy`` (the weights copy). ``model`` is the document
the reader walks: pygltflib's object model as data (no command imports pygltflib).
"""

from __future__ import annotations

import importlib

#: the package's names and the module each comes from, imported when first asked for: a batch's
#: parent reads its inputs' JSON through ``container`` alone (numpy and the reader and writers
#: were 0.19 s of it before its workers could start)
_EXPORTS = {"write_weights_copy": "copy", "load_asset": "read", "primitive_attribute": "read",
            "read_accessor": "read", "BakedGlbWriter": "write", "FrameSource": "write", "frame_source": "write",
            "write_frame_glb": "write"}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dwskin.gltf' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"dwskin.gltf.{module}"), name)
    globals()[name] = value
    return value
