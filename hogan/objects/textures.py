"""Procedural texture atlases for the YCB-like objects of :mod:`hogan.objects.procedural`.

Every texture is painted with numpy and OpenCV drawing calls only (deterministic for a given
OpenCV build) into a square RGB ``uint8`` atlas, ``(S, S, 3)``, row 0 at the top. A *region*
is a UV rectangle ``(u0, v0, u1, v1)`` (origin bottom-left, ``v`` up); its pixels are the
rectangle ``x in [u0 S, u1 S)``, ``y in [(1 - v1) S, (1 - v0) S)``. Each chart of a mesh owns
one region, painted on a canvas in the chart's own orientation (canvas x follows ``u``, canvas
rows go down as ``v`` decreases), so text drawn left-to-right reads correctly on the surface
seen from outside. After painting, each region's border pixels are replicated a few texels into
the gutter around it so that bilinear lookups at chart edges never mix in a neighbour.

The patterns are deliberately strong and asymmetric (text, stripes, spots, barcodes) so that
pose and texture transfer are visible in renders.
"""
from __future__ import annotations

from typing import Dict, Sequence, Tuple

import cv2
import numpy as np

__all__ = [
    "Region", "TextureAtlas", "value_noise", "draw_text", "draw_text_rotated", "draw_barcode",
    "cracker_box_texture", "soup_can_texture", "mustard_bottle_texture", "mug_texture",
    "banana_texture", "ball_texture",
]

Region = Tuple[float, float, float, float]
Color = Tuple[int, int, int]

_FONT = cv2.FONT_HERSHEY_DUPLEX
_FONT_BOLD = cv2.FONT_HERSHEY_TRIPLEX


class TextureAtlas:
    """A square ``(size, size, 3)`` uint8 atlas with UV-region canvases (see module docs)."""

    def __init__(self, size: int, background: Color = (128, 128, 128), gutter: int = 3):
        if not isinstance(size, (int, np.integer)) or size < 16:
            raise ValueError(f"texture size must be an int >= 16, got {size!r}")
        self.size = int(size)
        self.gutter = int(gutter)
        self.image = np.empty((self.size, self.size, 3), dtype=np.uint8)
        self.image[:] = background

    def rect(self, region: Region) -> Tuple[int, int, int, int]:
        """Pixel rectangle ``(x0, y0, x1, y1)`` (half-open) of a UV region."""
        u0, v0, u1, v1 = region
        if not (0.0 <= u0 < u1 <= 1.0 and 0.0 <= v0 < v1 <= 1.0):
            raise ValueError(f"region must satisfy 0 <= u0 < u1 <= 1 and 0 <= v0 < v1 <= 1, got {region}")
        s = self.size
        x0, x1 = int(round(u0 * s)), int(round(u1 * s))
        y0, y1 = int(round((1.0 - v1) * s)), int(round((1.0 - v0) * s))
        return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)

    def canvas(self, region: Region, fill: Color) -> np.ndarray:
        """A fresh ``(h, w, 3)`` uint8 canvas for ``region``, filled with ``fill``."""
        x0, y0, x1, y1 = self.rect(region)
        c = np.empty((y1 - y0, x1 - x0, 3), dtype=np.uint8)
        c[:] = fill
        return c

    def paste(self, region: Region, canvas: np.ndarray) -> None:
        """Write ``canvas`` into ``region`` and replicate its border into the gutter."""
        x0, y0, x1, y1 = self.rect(region)
        if canvas.shape != (y1 - y0, x1 - x0, 3):
            raise ValueError(f"canvas shape {canvas.shape} does not match region {region} -> {(y1 - y0, x1 - x0, 3)}")
        g = self.gutter
        padded = cv2.copyMakeBorder(canvas, g, g, g, g, cv2.BORDER_REPLICATE)
        s = self.size
        gx0, gy0 = max(x0 - g, 0), max(y0 - g, 0)
        gx1, gy1 = min(x1 + g, s), min(y1 + g, s)
        self.image[gy0:gy1, gx0:gx1] = padded[gy0 - (y0 - g):gy1 - (y0 - g), gx0 - (x0 - g):gx1 - (x0 - g)]
        self.image[y0:y1, x0:x1] = canvas


def value_noise(height: int, width: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth noise ``(height, width)`` float32 in ``[0, 1]``: a ``cells x cells`` random grid, cubic-upsampled."""
    grid = rng.random((cells + 3, cells + 3)).astype(np.float32)
    up = cv2.resize(grid, (width + 2 * (width // cells + 1), height + 2 * (height // cells + 1)),
                    interpolation=cv2.INTER_CUBIC)
    oy, ox = height // cells + 1, width // cells + 1
    return np.clip(up[oy:oy + height, ox:ox + width], 0.0, 1.0)


def _font_scale(text: str, font: int, box_w: float, box_h: float, thickness: int) -> float:
    (tw, th), base = cv2.getTextSize(text, font, 1.0, thickness)
    return max(min(box_w / max(tw, 1), box_h / max(th + base, 1)), 0.05)


def draw_text(img: np.ndarray, text: str, box: Sequence[float], color: Color, font: int = _FONT,
              thickness_frac: float = 0.09) -> None:
    """Draw ``text`` as large as fits in ``box = (x0, y0, x1, y1)`` (pixels), centred, anti-aliased."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    thick = max(1, int(round(thickness_frac * bh)))
    scale = _font_scale(text, font, bw, bh, thick)
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (int(round(x0 + (bw - tw) / 2)), int(round(y0 + (bh + th - base) / 2)))
    cv2.putText(img, text, org, font, scale, color, thick, cv2.LINE_AA)


def draw_text_rotated(img: np.ndarray, text: str, box: Sequence[int], color: Color, quarter_turns: int,
                      font: int = _FONT) -> None:
    """Draw ``text`` in ``box`` (pixels) rotated counter-clockwise by ``quarter_turns * 90`` degrees."""
    x0, y0, x1, y1 = (int(b) for b in box)
    sub = img[y0:y1, x0:x1]
    # Draw upright on a copy turned the other way, then turn it back into place.
    rot = np.ascontiguousarray(np.rot90(sub, -quarter_turns))
    draw_text(rot, text, (0, 0, rot.shape[1], rot.shape[0]), color, font)
    img[y0:y1, x0:x1] = np.rot90(rot, quarter_turns)


def draw_barcode(img: np.ndarray, box: Sequence[int], rng: np.random.Generator,
                 ink: Color = (10, 10, 10), paper: Color = (250, 250, 250)) -> None:
    """A white box with random black bars of 1-3 module widths (pixels ``box = (x0, y0, x1, y1)``)."""
    x0, y0, x1, y1 = (int(b) for b in box)
    cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), paper, -1)
    widths = rng.integers(1, 4, size=64)
    unit = max(1.0, (x1 - x0 - 4) / float(widths.sum()))
    x = x0 + 2.0
    for k, w in enumerate(widths):
        nx = x + w * unit
        if k % 2 == 0 and nx <= x1 - 2:
            cv2.rectangle(img, (int(x), y0 + 2), (max(int(nx) - 1, int(x)), y1 - 3), ink, -1)
        x = nx


def _px(canvas: np.ndarray, fx: float, fy: float) -> Tuple[int, int]:
    """Fractional canvas position -> integer pixel."""
    h, w = canvas.shape[:2]
    return int(round(fx * (w - 1))), int(round(fy * (h - 1)))


def _box(canvas: np.ndarray, fx0: float, fy0: float, fx1: float, fy1: float) -> Tuple[float, float, float, float]:
    h, w = canvas.shape[:2]
    return fx0 * w, fy0 * h, fx1 * w, fy1 * h


def _tint(canvas: np.ndarray, amount: np.ndarray) -> None:
    """Multiply the canvas by ``amount (h, w)`` (darkening/lightening), in place."""
    canvas[:] = np.clip(canvas.astype(np.float32) * amount[..., None], 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------- objects
def cracker_box_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the cracker box; ``layout`` has regions ``front, back, left, right, top, bottom``.

    Each box face region is seen from outside with the box's +z up on the four sides."""
    rng = np.random.default_rng(3)
    atlas = TextureAtlas(size)
    red, yellow, white, blue, dark = (200, 30, 35), (250, 210, 40), (245, 245, 240), (30, 70, 170), (30, 20, 20)
    # Front: red with a big yellow title, a cracker drawing and a blue corner badge.
    c = atlas.canvas(layout["front"], red)
    h, w = c.shape[:2]
    cv2.rectangle(c, _px(c, 0.0, 0.0), _px(c, 1.0, 0.22), yellow, -1)
    draw_text(c, "CHEEZ", _box(c, 0.06, 0.02, 0.94, 0.20), red, _FONT_BOLD, 0.12)
    draw_text(c, "CRACKERS", _box(c, 0.05, 0.26, 0.95, 0.40), yellow, _FONT_BOLD, 0.12)
    cx, cy = _px(c, 0.42, 0.66)
    side = int(0.25 * min(h, w))
    cv2.rectangle(c, (cx - side, cy - side), (cx + side, cy + side), (230, 160, 60), -1)
    for k in range(9):
        dx, dy = (k % 3 - 1) * side // 2, (k // 3 - 1) * side // 2
        cv2.circle(c, (cx + dx, cy + dy), max(1, side // 10), (150, 80, 20), -1, cv2.LINE_AA)
    cv2.circle(c, _px(c, 0.84, 0.90), max(2, int(0.11 * w)), blue, -1, cv2.LINE_AA)
    draw_text(c, "NEW", _box(c, 0.75, 0.86, 0.93, 0.94), white)
    atlas.paste(layout["front"], c)
    # Back: white panel with a nutrition table and a diagonal blue band.
    c = atlas.canvas(layout["back"], white)
    h, w = c.shape[:2]
    pts = np.array([_px(c, 0.0, 0.55), _px(c, 1.0, 0.30), _px(c, 1.0, 0.42), _px(c, 0.0, 0.67)], np.int32)
    cv2.fillPoly(c, [pts], blue, cv2.LINE_AA)
    draw_text(c, "NUTRITION", _box(c, 0.08, 0.03, 0.92, 0.14), dark)
    for k in range(6):
        y = int((0.17 + 0.06 * k) * h)
        cv2.line(c, (int(0.08 * w), y), (int(0.92 * w), y), dark, 1)
        cv2.rectangle(c, (int(0.60 * w), y + 2), (int((0.62 + 0.05 * (k + 1)) * w), y + max(3, h // 60)), red, -1)
    draw_barcode(c, (int(0.55 * w), int(0.80 * h), int(0.93 * w), int(0.95 * h)), rng)
    draw_text(c, "BACK", _box(c, 0.08, 0.80, 0.45, 0.94), red)
    atlas.paste(layout["back"], c)
    # Sides: different colours, vertical text (reads bottom-to-top on the left side).
    c = atlas.canvas(layout["left"], (40, 140, 60))
    h, w = c.shape[:2]
    cv2.rectangle(c, (0, 0), (w - 1, h // 6), yellow, -1)
    draw_text_rotated(c, "BAKED SNACK", (0, h // 5, w, h - 2), white, 1)
    atlas.paste(layout["left"], c)
    c = atlas.canvas(layout["right"], yellow)
    h, w = c.shape[:2]
    for k in range(0, h, max(4, h // 10)):
        cv2.line(c, (0, k), (w - 1, k + w // 2), red, max(1, w // 12), cv2.LINE_AA)
    draw_text_rotated(c, "27 OZ", (w // 6, h // 4, w - w // 6, 3 * h // 4), dark, 3)
    atlas.paste(layout["right"], c)
    # Top: opening flap with an arrow; bottom: a grid and a barcode.
    c = atlas.canvas(layout["top"], (240, 120, 30))
    h, w = c.shape[:2]
    draw_text(c, "OPEN", _box(c, 0.05, 0.15, 0.55, 0.85), white)
    cv2.arrowedLine(c, _px(c, 0.62, 0.5), _px(c, 0.95, 0.5), white, max(1, h // 8), cv2.LINE_AA, tipLength=0.35)
    atlas.paste(layout["top"], c)
    c = atlas.canvas(layout["bottom"], (180, 180, 200))
    h, w = c.shape[:2]
    for k in range(1, 8):
        cv2.line(c, (k * w // 8, 0), (k * w // 8, h - 1), (90, 90, 120), 1)
    draw_barcode(c, (int(0.08 * w), int(0.2 * h), int(0.6 * w), int(0.8 * h)), rng)
    draw_text(c, "B", _box(c, 0.68, 0.1, 0.95, 0.9), red)
    atlas.paste(layout["bottom"], c)
    return atlas.image


def soup_can_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the soup can; regions ``side`` (band: u around, v up), ``top`` and ``bottom`` (disks)."""
    rng = np.random.default_rng(5)
    atlas = TextureAtlas(size)
    red, white, gold, dark = (190, 20, 30), (245, 245, 245), (215, 170, 50), (25, 25, 25)
    c = atlas.canvas(layout["side"], white)
    h, w = c.shape[:2]
    cv2.rectangle(c, (0, 0), (w - 1, int(0.48 * h)), red, -1)
    cv2.rectangle(c, (0, int(0.45 * h)), (w - 1, int(0.50 * h)), gold, -1)
    draw_text(c, "TOMATO", _box(c, 0.03, 0.10, 0.47, 0.36), white, _FONT_BOLD, 0.12)
    draw_text(c, "SOUP", _box(c, 0.08, 0.56, 0.42, 0.80), red, _FONT_BOLD, 0.12)
    cv2.circle(c, _px(c, 0.25, 0.90), max(2, int(0.07 * h)), gold, -1, cv2.LINE_AA)
    # Back half: nutrition stripes and a barcode make the can's rotation visible.
    for k in range(7):
        x = int((0.55 + 0.05 * k) * w)
        cv2.line(c, (x, int(0.56 * h)), (x, int(0.92 * h)), (60, 60, 160) if k % 2 else dark, max(1, w // 200))
    draw_barcode(c, (int(0.78 * w), int(0.60 * h), int(0.96 * w), int(0.90 * h)), rng)
    draw_text(c, "CONDENSED", _box(c, 0.52, 0.10, 0.98, 0.30), gold)
    atlas.paste(layout["side"], c)
    for key, label in (("top", "OPEN"), ("bottom", "LOT 42")):
        c = atlas.canvas(layout[key], (150, 150, 155))
        h, w = c.shape[:2]
        for k in range(1, 5):
            cv2.circle(c, (w // 2, h // 2), int(k * 0.11 * w), (110, 110, 118), max(1, w // 60), cv2.LINE_AA)
        if key == "top":
            cv2.ellipse(c, _px(c, 0.5, 0.26), (int(0.16 * w), int(0.08 * h)), 0, 0, 360, (200, 200, 205), -1,
                        cv2.LINE_AA)
            cv2.line(c, _px(c, 0.5, 0.5), _px(c, 0.5, 0.3), (60, 60, 60), max(1, w // 40))
        draw_text(c, label, _box(c, 0.28, 0.55, 0.72, 0.72), red)
        atlas.paste(layout[key], c)
    return atlas.image


def mustard_bottle_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the mustard bottle; regions ``body`` and ``upper`` (bands), ``bottom``, ``top`` (disks)."""
    rng = np.random.default_rng(7)
    atlas = TextureAtlas(size)
    yellow, red, blue, white, dark = (245, 200, 20), (210, 30, 30), (25, 60, 160), (250, 250, 250), (30, 30, 30)
    c = atlas.canvas(layout["body"], yellow)
    h, w = c.shape[:2]
    _tint(c, 0.9 + 0.1 * value_noise(h, w, 6, rng))
    cv2.ellipse(c, _px(c, 0.25, 0.48), (int(0.21 * w), int(0.30 * h)), 0, 0, 360, blue, -1, cv2.LINE_AA)
    cv2.ellipse(c, _px(c, 0.25, 0.48), (int(0.19 * w), int(0.27 * h)), 0, 0, 360, white, -1, cv2.LINE_AA)
    draw_text(c, "MUSTARD", _box(c, 0.07, 0.36, 0.43, 0.52), red, _FONT_BOLD, 0.14)
    draw_text(c, "classic", _box(c, 0.12, 0.54, 0.38, 0.66), blue)
    pts = np.array([_px(c, 0.05, 0.88), _px(c, 0.45, 0.80), _px(c, 0.45, 0.86), _px(c, 0.05, 0.94)], np.int32)
    cv2.fillPoly(c, [pts], red, cv2.LINE_AA)
    draw_barcode(c, (int(0.70 * w), int(0.55 * h), int(0.90 * w), int(0.80 * h)), rng)
    draw_text(c, "NET WT 14 OZ", _box(c, 0.56, 0.15, 0.96, 0.27), dark)
    atlas.paste(layout["body"], c)
    c = atlas.canvas(layout["upper"], red)
    h, w = c.shape[:2]
    cv2.rectangle(c, (0, int(0.55 * h)), (w - 1, h - 1), yellow, -1)
    for k in range(12):
        x = k * w // 12
        cv2.line(c, (x, 0), (x + w // 24, int(0.5 * h)), (150, 10, 10), max(1, w // 120), cv2.LINE_AA)
    draw_text(c, "PUSH", _box(c, 0.05, 0.60, 0.30, 0.95), red)
    atlas.paste(layout["upper"], c)
    for key, fill in (("bottom", (230, 185, 25)), ("top", red)):
        c = atlas.canvas(layout[key], fill)
        h, w = c.shape[:2]
        cv2.line(c, _px(c, 0.15, 0.5), _px(c, 0.85, 0.5), dark, max(1, w // 30), cv2.LINE_AA)
        cv2.circle(c, _px(c, 0.5, 0.25), max(1, w // 10), blue, -1, cv2.LINE_AA)
        atlas.paste(layout[key], c)
    return atlas.image


def mug_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the mug; regions ``outer``, ``inner`` (bands), ``rim`` (annulus), ``bottom``,
    ``inner_bottom`` (disks) and ``handle`` (band: u around the tube, v along it)."""
    rng = np.random.default_rng(11)
    atlas = TextureAtlas(size)
    navy, orange, cream, teal = (25, 40, 95), (240, 120, 30), (240, 230, 210), (30, 150, 150)
    c = atlas.canvas(layout["outer"], navy)
    h, w = c.shape[:2]
    for k in range(14):
        x = int(rng.random() * w)
        y = int(rng.random() * h)
        cv2.circle(c, (x, y), max(1, int((0.01 + 0.02 * rng.random()) * w)), teal, -1, cv2.LINE_AA)
    cv2.rectangle(c, (0, int(0.05 * h)), (w - 1, int(0.14 * h)), orange, -1)
    # The handle sits at u = 0.5: the logo faces the drinker (u ~ 0.75), the text the other way.
    draw_text(c, "HOGAN", _box(c, 0.02, 0.30, 0.36, 0.62), cream, _FONT_BOLD, 0.12)
    cv2.circle(c, _px(c, 0.76, 0.50), max(2, int(0.22 * h)), orange, -1, cv2.LINE_AA)
    draw_text(c, "22", _box(c, 0.71, 0.38, 0.81, 0.62), navy, _FONT_BOLD, 0.14)
    atlas.paste(layout["outer"], c)
    c = atlas.canvas(layout["inner"], cream)
    h, w = c.shape[:2]
    cv2.rectangle(c, (0, 0), (w - 1, int(0.12 * h)), orange, -1)
    for k in range(0, w, max(6, w // 16)):
        cv2.line(c, (k, int(0.12 * h)), (k, h - 1), (200, 190, 170), 1)
    draw_text(c, "COFFEE", _box(c, 0.1, 0.3, 0.45, 0.7), (150, 90, 40))
    atlas.paste(layout["inner"], c)
    c = atlas.canvas(layout["rim"], cream)
    h, w = c.shape[:2]
    for a in range(0, 360, 30):
        cv2.ellipse(c, (w // 2, h // 2), (int(0.47 * w), int(0.47 * h)), 0, a, a + 12, orange, max(2, w // 12))
    atlas.paste(layout["rim"], c)
    for key, label in (("bottom", "TORCH"), ("inner_bottom", "DRINK")):
        c = atlas.canvas(layout[key], cream if key == "bottom" else (200, 150, 90))
        draw_text(c, label, _box(c, 0.18, 0.38, 0.82, 0.62), navy)
        cv2.circle(c, _px(c, 0.5, 0.2), max(1, c.shape[1] // 12), orange, -1, cv2.LINE_AA)
        atlas.paste(layout[key], c)
    c = atlas.canvas(layout["handle"], orange)
    h, w = c.shape[:2]
    for k in range(0, h, max(4, h // 12)):
        cv2.line(c, (0, k), (w - 1, k), navy, max(1, h // 60))
    cv2.rectangle(c, (0, 0), (w // 4, h - 1), cream, -1)
    atlas.paste(layout["handle"], c)
    return atlas.image


def banana_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the banana; region ``peel`` (band: u around the fruit, v from tip to stem)."""
    rng = np.random.default_rng(13)
    atlas = TextureAtlas(size)
    c = atlas.canvas(layout["peel"], (240, 205, 50))
    h, w = c.shape[:2]
    _tint(c, 0.8 + 0.25 * value_noise(h, w, 8, rng))
    # Green towards the stem (top rows = high v = stem end), dark tip at the bottom rows.
    rows = np.linspace(1.0, 0.0, h)[:, None]
    green = np.clip((rows - 0.80) / 0.2, 0.0, 1.0)
    cf = c.astype(np.float32)
    cf = cf * (1 - green[..., None]) + np.array([110, 150, 40], np.float32) * green[..., None]
    c[:] = np.clip(cf, 0, 255).astype(np.uint8)
    cv2.rectangle(c, (0, int(0.965 * h)), (w - 1, h - 1), (60, 45, 20), -1)
    cv2.rectangle(c, (0, 0), (w - 1, int(0.02 * h)), (80, 100, 30), -1)
    for k in range(5):  # ridges of the five-sided cross-section
        x = int(k * w / 5)
        cv2.line(c, (x, 0), (x, h - 1), (170, 140, 30), max(1, w // 100))
    for _ in range(40):
        x, y = int(rng.random() * w), int((0.1 + 0.8 * rng.random()) * h)
        ax = max(1, int((0.005 + 0.015 * rng.random()) * w))
        cv2.ellipse(c, (x, y), (ax, ax * 2), 0, 0, 360, (100, 65, 25), -1, cv2.LINE_AA)
    cv2.ellipse(c, _px(c, 0.30, 0.45), (int(0.12 * w), int(0.07 * h)), 0, 0, 360, (30, 80, 190), -1, cv2.LINE_AA)
    draw_text(c, "BANANA", _box(c, 0.20, 0.41, 0.40, 0.49), (250, 250, 250))
    draw_text(c, "HO3D", _box(c, 0.62, 0.30, 0.88, 0.40), (90, 60, 20))
    atlas.paste(layout["peel"], c)
    return atlas.image


def ball_texture(size: int, layout: Dict[str, Region]) -> np.ndarray:
    """Atlas for the ball; region ``sphere`` (band: u = longitude, v from the south to the north pole)."""
    rng = np.random.default_rng(17)
    atlas = TextureAtlas(size)
    c = atlas.canvas(layout["sphere"], (255, 255, 255))
    h, w = c.shape[:2]
    colours = [(220, 40, 40), (250, 250, 250), (40, 90, 220), (250, 210, 30), (40, 170, 70), (250, 250, 250)]
    # Gores twisted by one gore width from pole to pole, so no flip of the ball looks the same.
    for k, col in enumerate(colours + colours[:1]):
        x0, x1 = (k - 1) * w // 6, k * w // 6
        pts = np.array([(x0, h - 1), (x1, h - 1), (x1 + w // 6, 0), (x0 + w // 6, 0)], np.int32)
        cv2.fillPoly(c, [pts], col, cv2.LINE_AA)
    _tint(c, 0.85 + 0.2 * value_noise(h, w, 10, rng))
    cv2.rectangle(c, (0, int(0.46 * h)), (w - 1, int(0.54 * h)), (20, 20, 20), -1)
    draw_text(c, "HOGAN", _box(c, 0.03, 0.465, 0.30, 0.535), (250, 250, 250))
    draw_text(c, "7", _box(c, 0.55, 0.20, 0.70, 0.42), (20, 20, 20), _FONT_BOLD, 0.16)
    star = []
    for k in range(10):
        ang = np.pi / 2 + k * np.pi / 5
        rad = (0.07 if k % 2 == 0 else 0.03) * w
        star.append((int(0.86 * w + rad * np.cos(ang)), int(0.70 * h - rad * np.sin(ang) * 1.0)))
    cv2.fillPoly(c, [np.array(star, np.int32)], (20, 20, 20), cv2.LINE_AA)
    atlas.paste(layout["sphere"], c)
    return atlas.image
