"""glTF 2.0 in and out: one container/accessor layer shared by the reader and every writer.

``container`` (GLB chunks, JSON, buffers, images: bytes), ``accessors`` (decode and encode,
bufferViews, alignment), ``read`` (a file to `dwskin.asset.Asset`, once), ``write`` (frame
meshes, the baked morph-target file) and ``copy`` (the weights copy). ``model`` is the document
the reader walks: pygltflib's object model as data (no command imports pygltflib).
"""

from dwskin.gltf.copy import write_weights_copy
from dwskin.gltf.read import load_asset, primitive_attribute, read_accessor
from dwskin.gltf.write import BakedGlbWriter, FrameSource, frame_source, write_frame_glb

__all__ = ["load_asset", "read_accessor", "primitive_attribute", "write_frame_glb",
           "BakedGlbWriter", "FrameSource", "frame_source", "write_weights_copy"]
