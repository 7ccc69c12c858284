"""Where the tests find the Khronos sample assets: ``shared/assets`` beside the checkout (as
CI lays it out), else the workplace's ``/work/shared/assets``."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_CANDIDATES = (ROOT.parent / "shared" / "assets", Path("/work/shared/assets"))
ASSETS = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
ASSET_FILES = sorted(p for p in ASSETS.glob("*/*") if p.suffix in (".glb", ".gltf"))
