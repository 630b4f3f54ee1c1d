"""A top-down picture of the corridor around the ego, drawn with numpy alone (no display, no
SUMO GUI): what ``OffRampEnv.render()`` returns for ``render_mode="rgb_array"``.

The picture is in the corridor's Frenet frame (the road straightened: s to the right, y, left
positive, up), ``BEHIND_M`` behind the ego to ``AHEAD_M`` ahead, ``HALF_WIDTH_M`` either side of
it, ``PX_PER_M`` pixels per metre: grass, the lanes as asphalt (the off-ramp darker and
yellowish, the on-ramp bluish), white lane lines, the off-ramp's start as a yellow line across,
the ego green, the vehicles in its six neighbour slots blue, the other vehicles light grey, each
as its rotated footprint.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

BEHIND_M = 50.0
AHEAD_M = 100.0
HALF_WIDTH_M = 20.0
PX_PER_M = 4.0
WIDTH_PX = int((BEHIND_M + AHEAD_M) * PX_PER_M)
HEIGHT_PX = int(2 * HALF_WIDTH_M * PX_PER_M)

GRASS = (58, 104, 52)
ASPHALT = (88, 88, 92)
OFF_RAMP = (110, 100, 60)
ON_RAMP = (80, 90, 120)
LINE = (235, 235, 235)
EXIT = (250, 210, 0)
EGO = (40, 210, 60)
SLOT = (60, 120, 255)
OTHER = (200, 200, 200)


def frame_of(render_frame: Callable[..., Optional[dict]]) -> Optional[dict]:
    """What ``draw`` asks of ``render_frame``, fetched now (to draw it later)."""
    return render_frame(BEHIND_M, AHEAD_M, WIDTH_PX)


def draw(render_frame: Callable[..., Optional[dict]]) -> np.ndarray:
    """The picture (HEIGHT_PX, WIDTH_PX, 3) uint8 from ``EpisodeCore.render_frame``; grass
    alone before the first reset."""
    img = np.empty((HEIGHT_PX, WIDTH_PX, 3), dtype=np.uint8)
    img[:] = GRASS
    frame = frame_of(render_frame)
    if frame is None:
        return img
    ego_s, ego_y = float(frame["ego_s"]), float(frame["ego_y"])
    half = float(frame["lane_width_m"]) / 2.0
    rows_y = ego_y + HALF_WIDTH_M - (np.arange(HEIGHT_PX) + 0.5) / PX_PER_M  # y of each pixel row (m)
    cols = np.arange(WIDTH_PX)
    for name, centre in frame["lanes"].items():
        centre = np.asarray(centre, dtype=float)
        colour = OFF_RAMP if name == "off_ramp" else ON_RAMP if name == "on_ramp" else ASPHALT
        ok = np.isfinite(centre)
        inside = ok[None, :] & (np.abs(rows_y[:, None] - np.where(ok, centre, 0.0)[None, :]) <= half)
        img[inside] = colour
        # Lane lines at both edges, dashed (3 m on, 3 m off along s).
        dashed = ((cols / PX_PER_M) % 6.0) < 3.0
        for edge in (centre - half, centre + half):
            r = np.round((ego_y + HALF_WIDTH_M - edge) * PX_PER_M - 0.5)
            good = ok & dashed & (r >= 0) & (r < HEIGHT_PX)
            img[r[good].astype(int), cols[good]] = LINE
    exit_col = int(round((float(frame["exit_start_s"]) - ego_s + BEHIND_M) * PX_PER_M))
    if 0 <= exit_col < WIDTH_PX:
        img[:, max(0, exit_col - 1):exit_col + 1] = EXIT
    vehicles = np.asarray(frame["vehicles"], dtype=float)
    # Others first, the ego last (on top).
    for s, y, psi, length, width, kind in sorted(vehicles.tolist(), key=lambda r: -r[5]):
        colour = EGO if kind == 0 else SLOT if kind == 1 else OTHER
        _fill_box(img, (s - ego_s + BEHIND_M) * PX_PER_M, (ego_y + HALF_WIDTH_M - y) * PX_PER_M, psi, length * PX_PER_M,
                  width * PX_PER_M, colour)
    return img


def _fill_box(img: np.ndarray, cx: float, cy: float, psi: float, length: float, width: float, colour: tuple) -> None:
    """Fills the rectangle centred at pixel (cx, cy), `length` x `width` pixels, turned by `psi`
    (rad, counter-clockwise: rows grow downwards, so the row component is negated)."""
    r = 0.5 * np.hypot(length, width)
    x0, x1 = int(max(0, np.floor(cx - r))), int(min(img.shape[1], np.ceil(cx + r) + 1))
    y0, y1 = int(max(0, np.floor(cy - r))), int(min(img.shape[0], np.ceil(cy + r) + 1))
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    dx, dy = xx + 0.5 - cx, -(yy + 0.5 - cy)
    c, s = np.cos(psi), np.sin(psi)
    along, across = dx * c + dy * s, -dx * s + dy * c
    mask = (np.abs(along) <= length / 2.0) & (np.abs(across) <= width / 2.0)
    img[y0:y1, x0:x1][mask] = colour
