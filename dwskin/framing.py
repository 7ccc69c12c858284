"""What a comparison sheet's camera looks at: the character's front, the twist limb, the cell's shape.

Positions are world-space (p, 3) float; a skeleton pose is ``world`` (f, N, 4, 4) over all
nodes. The camera itself is made by :func:`dwskin.render.fit_camera`; this module decides
from the character which way "front" is, which points must be in every cell, and how wide a
cell is for its height.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from dwskin.render import Camera, camera_basis, content_aspect, fit_camera, tile_size

#: world up: glTF's +Y (SPEC §1)
UP = np.array([0.0, 1.0, 0.0])
#: a cell is at most this many times wider than tall (or taller than wide): a straight limb
#: seen side-on would otherwise give a sliver
MAX_TILE_ASPECT = 4.0
#: every framed point lies within 1 / margin of a cell's half-width and half-height
FOCUS_MARGIN = 1.12
#: a left–right line shorter than this share of the skeleton's extent says nothing
MIN_LATERAL = 0.02

# "Left"/"Right" anywhere (Mixamo's mixamorig:LeftForeArm, Fox's b_RightForeArm_07, VRM's
# leftLowerArm), or a lone L / R after a separator (CesiumMan's leg_joint_L_2, rigify's
# forearm.L, Unreal's calf_l, 3ds Max's "Bip01 L Forearm", "LArm"), not the L of a word
# ("Leg", "LOWERARM") nor the R of "ROOT"
_LEFT = re.compile(r"(?i:left)|(?<![A-Za-z])[Ll](?![a-z]|[A-Z]{2})")
_RIGHT = re.compile(r"(?i:right)|(?<![A-Za-z])[Rr](?![a-z]|[A-Z]{2})")


def side_of(name: str) -> int:
    """+1 for a left-side joint name, −1 for a right-side one, 0 for neither or both."""
    return int(_LEFT.search(name) is not None) - int(_RIGHT.search(name) is not None)


def character_front(names: list[str], positions: np.ndarray, up=UP) -> np.ndarray | None:
    """(3,) unit: the side a character faces, from its left- and right-named joints, or None.

    Parameters
    ----------
    names : list[str], one per joint
    positions : (f, j, 3) or (j, 3) float
        The joints' world positions in the frames looked at.
    up : (3,) float

    Returns
    -------
    (3,) float or None
        ``normalize(L × up)`` with ``L`` the mean left joint minus the mean right joint,
        per frame and summed, its part along ``up`` removed: a character's left is its +X
        when it faces +Z with +Y up (glTF's convention), so ``X × Y = Z``. None when the
        names give no left or no right joint, or ``L`` is shorter than :data:`MIN_LATERAL`
        of the skeleton's extent (the sides are not apart across ``up``).
    """
    pos = np.asarray(positions, dtype=np.float64)
    pos = pos.reshape((-1,) + pos.shape[-2:]) if pos.ndim == 3 else pos[None]
    sides = np.array([side_of(n) for n in names], dtype=np.int64)
    if not (sides > 0).any() or not (sides < 0).any():
        return None
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    lateral = (pos[:, sides > 0].mean(axis=1) - pos[:, sides < 0].mean(axis=1)).sum(axis=0)
    lateral = lateral - u * (lateral @ u)
    length = float(np.linalg.norm(lateral))
    if not np.isfinite(length) or length <= MIN_LATERAL * _extent(pos) * len(pos):
        return None
    front = np.cross(lateral, u)
    return front / np.linalg.norm(front)


def _extent(points: np.ndarray) -> float:
    """The diagonal of the finite points' bounding box (0 for none)."""
    flat = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    return float(np.linalg.norm(np.ptp(flat, axis=0))) if len(flat) else 0.0


def _centre(points: np.ndarray) -> np.ndarray:
    """(3,) the mean of the finite points, NaN for none."""
    flat = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    return flat.mean(axis=0) if len(flat) else np.full(3, np.nan)


@dataclass
class SheetView:
    """One camera for every cell of a sheet.

    camera : Camera
    size : (int, int)          each cell's (width, height), pixels
    front : (3,) float         the character's front used for the named view
    front_from : str           ``"joint names"`` or ``"glTF +Z"`` (no left/right names)
    """

    camera: Camera
    size: tuple[int, int]
    front: np.ndarray
    front_from: str


def sheet_view(points: np.ndarray, view: str, long_side: int, names: list[str], joints: np.ndarray,
               all_points: np.ndarray | None = None, margin: float = FOCUS_MARGIN) -> SheetView:
    """The camera and cell size that show ``points`` from the character's ``view`` side.

    Parameters
    ----------
    points : (p, 3) float
        What every cell must show whole (the twist region and its limb in each frame shown).
    view : str
        ``front``, ``side``, ``top`` or ``three-quarter`` of the character
        (:func:`dwskin.render.camera_basis`), its front from :func:`character_front`; a
        side view looks from the side ``points`` are on.
    long_side : int
        The cell's longer side, pixels; the other follows the points' aspect seen from there,
        up to :data:`MAX_TILE_ASPECT`.
    names : list[str] and joints : (f, j, 3) float
        The skeleton's joint names and world positions in the frames shown.
    all_points : (q, 3) float or None
        Everything drawn (for the depth range).
    """
    front = character_front(names, joints)
    front_from = "joint names" if front is not None else "glTF +Z"
    basis_front = front if front is not None else np.array([0.0, 0.0, 1.0])
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    # the limb's side of the body, so a side view of a right forearm is not through the torso
    left = np.cross(UP, basis_front)
    offset = float((_centre(pts) - _centre(joints)) @ left) / np.linalg.norm(left)
    side = left * np.sign(offset) if abs(offset) > MIN_LATERAL * _extent(joints) else None
    direction, cam_up = camera_basis(view, UP, basis_front, side)
    w, h = tile_size(long_side, content_aspect(pts, direction, cam_up, margin), MAX_TILE_ASPECT)
    camera = fit_camera(pts, direction, cam_up, w / h, margin, all_points=all_points)
    return SheetView(camera, (w, h), basis_front / np.linalg.norm(basis_front), front_from)
