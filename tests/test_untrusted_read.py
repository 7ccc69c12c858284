"""Issue 12, what an input may make dwskin read: URIs stay inside the asset's folder, only
regular files, never past byteLength, nothing unused, images of the type they claim, and the
memory, node and number limits of the loader."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from dwskin.errors import InputError, LimitError
from dwskin.external import referenced_files
from dwskin.gltf_io import load_asset

from .gltf_builder import two_joint_strip

SECRET = b"root:x:0:0:SECRET-LINE-dwskin-test:/root:/bin/bash\n" * 4


def separate(tmp_path: Path, name: str = "m") -> tuple[Path, dict]:
    """A .gltf with its .bin beside it in ``tmp_path/asset``, and its JSON dict."""
    folder = tmp_path / "asset"
    folder.mkdir(exist_ok=True)
    b, _ = two_joint_strip()
    path = b.save(folder, name, "separate")
    return path, json.loads(path.read_text())


def save(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def outside_secret(tmp_path: Path, name: str = "outside.bin") -> Path:
    secret = tmp_path / name
    secret.write_bytes(SECRET)
    return secret


def refused(path: Path, uri: str, call=load_asset) -> str:
    """The one error line of reading ``path``; it names the file and the URI."""
    with pytest.raises(InputError) as info:
        call(path)
    line = info.value.line()
    assert "\n" not in line and str(path) in line
    return line


# --------------------------------------------------------------------------- referenced_files


def test_referenced_files_lists_the_input_and_its_buffer(tmp_path):
    path, _ = separate(tmp_path)
    assert referenced_files(path) == [Path(os.path.realpath(path)),
                                      Path(os.path.realpath(path.with_suffix(".bin")))]


def test_referenced_files_of_a_glb_is_the_glb(tmp_path):
    b, _ = two_joint_strip()
    path = b.save(tmp_path, "m", "glb")
    assert referenced_files(path) == [Path(os.path.realpath(path))]


@pytest.mark.parametrize("uri", ["../outside.bin", "..%2Foutside.bin", "%2E%2E/outside.bin",
                                 "sub/../../outside.bin", "file:///etc/passwd", "a\x00b.bin",
                                 "\\etc\\passwd", "C:\\outside.bin", "https://example.com/x.bin"])
def test_referenced_files_refuses_uris_outside(tmp_path, uri):
    path, doc = separate(tmp_path)
    outside_secret(tmp_path)
    doc["buffers"][0]["uri"] = uri
    line = refused(save(path, doc), uri, referenced_files)
    assert "outside" in line or "refused" in line
