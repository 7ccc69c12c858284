"""Which glTF extensions dwskin reads: the one place that answers a file's ``extensionsRequired``.

``extensionsRequired`` lists what a reader must understand to read the file at all (glTF 2.0
§3.12). An extension that only changes how the asset looks leaves the geometry dwskin reads
in core glTF, so the file is read and the writers carry the extension (the weights copy keeps
the whole JSON; a frame keeps the materials' ones). An extension that changes how vertices or
buffers are stored is refused unless `dwskin.gltf.accessors` decodes it; teaching the layer a
new encoding means decoding it there and moving its name out of `VERTEX_STORAGE_EXTENSIONS`.
"""

from __future__ import annotations

from dwskin.errors import InputError
from dwskin.external import printable
from dwskin.gltf.container import VALIDATOR_HINT

#: extensions that change how vertices or buffers are stored: a file requiring one cannot be
#: read without decoding it, which dwskin does not: (what it does, how to undo it) for the error line
VERTEX_STORAGE_EXTENSIONS = {
    "KHR_draco_mesh_compression": ("Draco-compressed meshes", "re-export it without mesh compression"),
    "EXT_meshopt_compression": ("meshopt-compressed buffers", "re-export it without mesh compression"),
    "KHR_meshopt_compression": ("meshopt-compressed buffers", "re-export it without mesh compression"),
    "KHR_mesh_quantization": ("quantized vertex attributes",
                              "re-export it unquantized, e.g. `gltf-transform dequantize IN OUT`"),
}
#: required extensions that only change how the asset looks (materials, textures, lights):
#: the geometry dwskin reads is core glTF, and the writers carry them; ``KHR_materials_`` is a prefix
CARRIED_EXTENSIONS = ("KHR_materials_", "KHR_texture_transform", "KHR_texture_basisu",
                      "EXT_texture_webp", "EXT_texture_avif", "KHR_lights_punctual")


def check_required_extensions(raw: dict, name: str) -> None:
    """Refuse a file that requires an extension dwskin cannot read, in one line.

    ``extensionsRequired`` lists what a reader must understand to read the file (glTF 2.0
    §3.12). Extensions that change only how the asset looks (`CARRIED_EXTENSIONS`) are read
    past and carried by the writers; one that changes how vertices are stored
    (`VERTEX_STORAGE_EXTENSIONS`) or that dwskin does not know is refused.
    """
    required = raw.get("extensionsRequired")
    if required is None:
        return
    if not isinstance(required, list) or not all(isinstance(e, str) for e in required):
        raise InputError("has an extensionsRequired that is not a list of names", name, hint=VALIDATOR_HINT)
    for extension in required:
        if extension.startswith(CARRIED_EXTENSIONS):
            continue
        # why: a name from the file is shown quoted and escaped unless it is a plain identifier
        shown = extension if extension.isidentifier() and len(extension) <= 60 else printable(extension, 60)
        if extension in VERTEX_STORAGE_EXTENSIONS:
            what, undo = VERTEX_STORAGE_EXTENSIONS[extension]
            raise InputError(f"requires {shown} ({what}), which dwskin does not decode", name,
                             hint=undo)
        carried = ", ".join(e + "*" if e.endswith("_") else e for e in CARRIED_EXTENSIONS)
        raise InputError(f"requires the glTF extension {shown}, which dwskin does not support (it "
                         f"reads core glTF 2.0 geometry and carries the extensions that only change "
                         f"looks: {carried})", name, hint="re-export the file without it")
