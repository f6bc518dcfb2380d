"""Procedural, seeded packaging artwork that is rich in SIFT features and never repeats.

Every face gets its own layout: gradient background, bands, a logo made of random polygons and
circles, a brand word, lines of small print in several Hershey fonts, optional barcode and
sprinkled marks. Only numpy and OpenCV drawing calls are used (deterministic).
"""

from __future__ import annotations

import cv2
import numpy as np

from .mesh import GUTTER, Face, Rect

FONTS = [
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_COMPLEX_SMALL,
    cv2.FONT_HERSHEY_SCRIPT_SIMPLEX,
    cv2.FONT_HERSHEY_PLAIN,
]
SYLLABLES = ["ka", "lo", "mi", "ra", "zen", "tu", "bo", "vex", "qui", "nor", "sa", "fi", "del",
             "pra", "cor", "ux", "ly", "gan", "tri", "mo", "ob", "es", "hal", "wi", "jun"]
AA = cv2.LINE_AA


def _colour(rng: np.random.Generator, dark: bool | None = None) -> tuple[int, int, int]:
    """A random saturated colour; dark=True/False biases its value."""
    hsv = np.uint8([[[rng.integers(0, 180), rng.integers(120, 256), rng.integers(60, 256)]]])
    if dark is True:
        hsv[0, 0, 2] = rng.integers(20, 90)
    elif dark is False:
        hsv[0, 0, 2] = rng.integers(200, 256)
        hsv[0, 0, 1] = rng.integers(20, 120)
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


def word(rng: np.random.Generator, n: int | None = None) -> str:
    """A pronounceable pseudo-brand word."""
    k = int(n if n is not None else rng.integers(2, 4))
    return "".join(SYLLABLES[int(i)] for i in rng.integers(0, len(SYLLABLES), k))


def _fit_text(img, text: str, box: tuple[int, int, int, int], font: int, colour, rng) -> None:
    """Draw `text` scaled to fit box (x, y, w, h)."""
    x, y, w, h = box
    thick = int(rng.integers(1, 4))
    (tw, th), base = cv2.getTextSize(text, font, 1.0, thick)
    scale = max(0.2, min(w / max(tw, 1), h / max(th + base, 1)))
    thick = max(1, int(thick * min(scale, 3)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    cv2.putText(img, text, (x + max(0, (w - tw) // 2), y + th + max(0, (h - th - base) // 2)),
                font, scale, colour, thick, AA)


def _background(img, rng) -> None:
    h, w = img.shape[:2]
    a, b = np.array(_colour(rng, dark=False), float), np.array(_colour(rng, dark=False), float)
    ang = rng.uniform(0, np.pi)
    yy, xx = np.mgrid[0:h, 0:w]
    t = (np.cos(ang) * xx / max(w, 1) + np.sin(ang) * yy / max(h, 1)) * 0.5 + 0.5
    t = np.clip(t * rng.uniform(0.4, 1.0), 0, 1)[..., None]
    img[:] = (a * (1 - t) + b * t).astype(np.uint8)


def _bands(img, rng) -> None:
    h, w = img.shape[:2]
    for _ in range(int(rng.integers(1, 4))):
        y0 = rng.uniform(-0.2, 1.0) * h
        thick = rng.uniform(0.04, 0.2) * h
        slope = rng.uniform(-0.4, 0.4) * h
        pts = np.array([[0, y0], [w, y0 + slope], [w, y0 + slope + thick], [0, y0 + thick]])
        cv2.fillPoly(img, [pts.astype(np.int32)], _colour(rng), AA)


def _logo(img, rng, cx: int, cy: int, r: int) -> None:
    """Concentric circles, a random star-polygon and a letter: unique per call."""
    if r < 4:
        return
    cv2.circle(img, (cx, cy), r, _colour(rng), -1, AA)
    cv2.circle(img, (cx, cy), max(1, int(r * rng.uniform(0.6, 0.9))), _colour(rng, True),
               max(1, r // 10), AA)
    n = int(rng.integers(5, 11))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = r * rng.uniform(0.3, 0.85, n)
    pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
    cv2.fillPoly(img, [pts], _colour(rng, False), AA)
    letter = chr(int(rng.integers(65, 91)))
    font = FONTS[int(rng.integers(0, len(FONTS)))]
    _fit_text(img, letter, (cx - r // 3, cy - r // 3, 2 * r // 3, 2 * r // 3), font,
              _colour(rng, True), rng)


def _small_print(img, rng, box: tuple[int, int, int, int]) -> None:
    """Several lines of small random text in mixed fonts."""
    x, y, w, h = box
    line = int(rng.integers(14, 22))
    ink = _colour(rng, True)
    yy = y + line
    while yy < y + h:
        font = FONTS[int(rng.integers(0, len(FONTS)))]
        words = " ".join(word(rng, int(rng.integers(1, 4))) for _ in range(6))
        scale = line / 30.0 * rng.uniform(0.8, 1.2)
        (tw, _), _ = cv2.getTextSize(words, font, scale, 1)
        words = words[: max(1, int(len(words) * min(1.0, w / max(tw, 1))))]
        cv2.putText(img, words, (x, yy), font, scale, ink, 1 + int(rng.integers(0, 2)), AA)
        yy += line + int(rng.integers(0, 5))


def _barcode(img, rng, box: tuple[int, int, int, int]) -> None:
    x, y, w, h = box
    cv2.rectangle(img, (x, y), (x + w, y + h), (250, 250, 250), -1)
    xx = x + 2
    while xx < x + w - 3:
        bw = int(rng.integers(1, 4))
        if rng.random() < 0.55:
            cv2.rectangle(img, (xx, y + 2), (xx + bw - 1, y + h - max(3, h // 5)), (10, 10, 10), -1)
        xx += bw
    digits = "".join(str(int(d)) for d in rng.integers(0, 10, 12))
    _fit_text(img, digits, (x, y + h - max(3, h // 5), w, max(3, h // 5)),
              cv2.FONT_HERSHEY_PLAIN, (10, 10, 10), rng)


def _marks(img, rng, n: int) -> None:
    """Sprinkled small shapes (triangles, dots, crosses) in random colours."""
    h, w = img.shape[:2]
    for _ in range(n):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = int(rng.integers(4, max(5, min(h, w) // 10)))
        kind = int(rng.integers(0, 3))
        c = _colour(rng)
        if kind == 0:
            cv2.circle(img, (x, y), s, c, -1, AA)
        elif kind == 1:
            pts = np.array([[x, y - s], [x + s, y + s], [x - s, y + s]], np.int32)
            cv2.fillPoly(img, [pts], c, AA)
        else:
            cv2.line(img, (x - s, y - s), (x + s, y + s), c, 2, AA)
            cv2.line(img, (x - s, y + s), (x + s, y - s), c, 2, AA)


def face_art(w: int, h: int, rng: np.random.Generator, brand: str) -> np.ndarray:
    """Artwork for one w x h face (BGR uint8)."""
    img = face_base(w, h, rng)
    _face_details(img, rng, brand)
    return img


def face_base(w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """A face's gradient background and bands (what a texture family shares)."""
    img = np.zeros((h, w, 3), np.uint8)
    _background(img, rng)
    _bands(img, rng)
    return img


def _face_details(img: np.ndarray, rng: np.random.Generator, brand: str) -> None:
    """Brand word, small print, logos, marks and barcode drawn over a face's base."""
    h, w = img.shape[:2]
    short = min(w, h)
    landscape = w >= h
    # Brand word across the upper part.
    font = FONTS[int(rng.integers(0, len(FONTS)))] | (cv2.FONT_ITALIC if rng.random() < 0.3 else 0)
    bh = int(h * rng.uniform(0.18, 0.3)) if landscape else int(h * 0.12)
    _fit_text(img, brand.upper() if rng.random() < 0.5 else brand.capitalize(),
              (int(w * 0.05), int(h * 0.04), int(w * 0.9), bh), font, _colour(rng, True), rng)
    # Logo and small print share the rest.
    r = int(short * rng.uniform(0.14, 0.24))
    cx = int(w * rng.uniform(0.2, 0.8))
    cy = int(h * rng.uniform(0.45, 0.75))
    _small_print(img, rng, (int(w * 0.05), int(h * 0.04) + bh, int(w * 0.9),
                            int(h * 0.92) - bh))
    _logo(img, rng, cx, cy, r)
    for _ in range(int(rng.integers(2, 4))):
        _logo(img, rng, int(w * rng.uniform(0.1, 0.9)), int(h * rng.uniform(0.1, 0.9)),
              int(r * rng.uniform(0.3, 0.6)))
    _marks(img, rng, int(8 + w * h / 1600))
    if short >= 40 and rng.random() < 0.6:
        bw, bhh = int(w * rng.uniform(0.25, 0.4)), int(h * rng.uniform(0.15, 0.3))
        _barcode(img, rng, (int(rng.uniform(0.02, 0.98) * (w - bw)),
                            int(rng.uniform(0.5, 0.98) * (h - bhh)), bw, bhh))


def atlas(faces: list[Face], rects: list[Rect], side: int, rng: np.random.Generator,
          brand: str, family: list[dict] | None = None,
          record: list[dict] | None = None) -> np.ndarray:
    """Square texture with each face's artwork in its rectangle (plus gutter bleed).

    ``record`` collects the generator state at the start of each face's artwork; a
    look-alike passes such states of its parent as ``family``: each face then gets the
    parent's background and bands (drawn from the parent's state) under its own details.
    """
    tex = np.full((side, side, 3), 128, np.uint8)
    for i, (face, rect) in enumerate(zip(faces, rects, strict=True)):
        w, h = rect.w + 2 * GUTTER, rect.h + 2 * GUTTER
        name = brand if face.name in ("top", "side") else word(rng)
        if record is not None:
            record.append(rng.bit_generator.state)
        if family is None:
            art = face_art(w, h, rng, name)
        else:
            parent = np.random.Generator(np.random.PCG64())
            parent.bit_generator.state = family[i]
            art = face_base(w, h, parent)
            _face_details(art, rng, name)
        x0, y0 = rect.x0 - GUTTER, rect.y0 - GUTTER
        tex[y0:y0 + h, x0:x0 + w] = art
    return tex


def wood(side: int, rng: np.random.Generator) -> np.ndarray:
    """Low-contrast wood grain for the table (smooth, so it stays small as PNG)."""
    yy, xx = np.mgrid[0:side, 0:side].astype(float)
    warp = cv2.GaussianBlur(rng.normal(0, 1, (side, side)), (0, 0), 25) * 60
    grain = 0.5 + 0.5 * np.sin((yy + warp) / side * 2 * np.pi * 14 + 0.02 * xx)
    base = np.array([70, 110, 150], float)  # BGR light oak
    img = base * (0.85 + 0.15 * grain[..., None])
    return np.clip(img, 0, 255).astype(np.uint8)
