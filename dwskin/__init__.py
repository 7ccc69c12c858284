"""dwskin: double-weight skinning (Li et al. 2013) for skinned glTF 2.0 assets."""

__version__ = "0.1.0"
