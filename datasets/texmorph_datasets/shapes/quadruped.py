"""Four-legged animals from one parametric skeleton, facing +X, +Z up.

Every category (dog, lion, cow, giraffe, horse, zebra, tiger) is a range of
:class:`Skeleton` proportions (body, legs, neck, head, tail) sampled from the seed, plus
optional features (ears, horns, mane, hooves, ossicones, tail tuft) and a coat. Parts
are closed surfaces that overlap (the mesh is their union, not a boolean union); each
owns a chart of a 1024x1024 atlas into which a solid (3D) coat texture is baked, so
patches and stripes run continuously across neck, body and legs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..solid import Noise3, stripes, voronoi
from ..textures import Atlas
from .geometry import Part, Solid, TexturedShape, assemble, capsule, cylinder, ellipsoid, tube

__all__ = ["Skeleton", "dog", "lion", "cow", "giraffe", "horse", "zebra", "tiger", "VERSION", "LABELS"]

VERSION = "2"
LABELS = ("body", "leg", "neck", "head", "tail")


@dataclass(frozen=True)
class Skeleton:
    """Proportions in scene units (an animal is ~2-3 units long before normalisation)."""

    body: tuple[float, float, float]  # half-length, half-width, half-height of the body
    leg_len: float  # ground to the body's centre line minus the body half-height
    leg_r: tuple[float, float]  # thigh and ankle radius
    neck_len: float
    neck_angle: float  # degrees above horizontal
    neck_r: tuple[float, float]  # at the shoulder, at the head
    head: tuple[float, float, float]  # half-length, half-width, half-height
    head_pitch: float  # degrees the head points below horizontal
    snout: float  # snout length as a fraction of the head length
    tail_len: float
    tail_angle: float  # degrees above horizontal at the root (negative: hanging)
    tail_r: float


Coat = Callable[[str], Callable[[np.ndarray, np.ndarray], np.ndarray]]


def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _sample(rng: np.random.Generator, ranges: dict) -> Skeleton:
    """Draw each field uniformly from its ``(lo, hi)`` range (tuples of ranges per component)."""

    def draw(r):
        if isinstance(r[0], tuple):
            return tuple(float(rng.uniform(*x)) for x in r)
        return float(rng.uniform(*r))

    return Skeleton(**{k: draw(v) for k, v in ranges.items()})


Add = Callable[..., None]  # add(part, texture height, texture width, coat key = the part's label)


def build_animal(
    sk: Skeleton, coat: Coat, category: str, seed: int, features: dict, rng: np.random.Generator
) -> TexturedShape:
    """Assemble body, legs, neck, head (+ snout, ears, eyes, horns), tail from ``sk``. The parts
    are added in a fixed order: it is the mesh's face order, so it is part of every split's hash."""
    zc = sk.leg_len + sk.body[2] * 0.75
    parts: list[tuple[Part, object, bool]] = []

    def add(part: Part, h: int, w: int, key: str | None = None):
        parts.append((part, Solid(h, w, coat(key or part.label)), True))

    _body_and_legs(sk, features, zc, add)
    neck_end = _neck(sk, features, zc, add)
    _head(sk, features, neck_end, add)
    _tail(sk, features, zc, add)
    return assemble(
        parts,
        LABELS,
        Atlas(1024),
        category,
        seed,
        f"texmorph_datasets.shapes:{category}",
        VERSION,
        {"skeleton": {k: getattr(sk, k) for k in sk.__dataclass_fields__}},
    )


def _body_and_legs(sk: Skeleton, features: dict, zc: float, add: Add) -> None:
    """The body (and a chest), and four legs of two capsules each (and hooves)."""
    bx, by, bz = sk.body
    add(ellipsoid([0, 0, zc], [bx, by, bz], "body", segments=64, rings=40), 240, 480)
    if features.get("chest"):
        add(
            ellipsoid([0.55 * bx, 0, zc + 0.05 * bz], [0.5 * bx, by * 1.08, bz * 1.08], "body", segments=40, rings=28),
            120,
            240,
        )
    hoof = features.get("hooves")
    for front in (True, False):
        for sy in (1, -1):
            hx = (0.68 if front else -0.66) * bx
            hip = np.array([hx, sy * 0.55 * by, zc - 0.35 * bz])
            knee = np.array([hx + (0.04 if front else -0.10) * sk.leg_len, sy * 0.58 * by, 0.5 * sk.leg_len])
            foot = np.array([hx + (0.02 if front else 0.02) * sk.leg_len, sy * 0.58 * by, sk.leg_r[1]])
            r_knee = 0.5 * (sk.leg_r[0] + sk.leg_r[1])
            add(capsule(hip, knee, sk.leg_r[0], r_knee, "leg", 20, 20), 80, 128, "leg_upper")
            add(capsule(knee, foot, r_knee, sk.leg_r[1], "leg", 20, 20), 80, 128, "leg_lower")
            if hoof:
                add(
                    cylinder(
                        foot - [0, 0, sk.leg_r[1]],
                        foot + [0, 0, 0.6 * sk.leg_r[1]],
                        sk.leg_r[1] * 1.15,
                        "leg",
                        20,
                        4,
                        radius1=sk.leg_r[1] * 1.02,
                    ),
                    32,
                    64,
                    "hoof",
                )


def _neck(sk: Skeleton, features: dict, zc: float, add: Add) -> np.ndarray:
    """The neck from the shoulder up and forward (and a horse's mane ridge); returns its end."""
    bx, _, bz = sk.body
    na = np.radians(sk.neck_angle)
    shoulder = np.array([0.72 * bx, 0, zc + 0.25 * bz])
    neck_dir = np.array([np.cos(na), 0, np.sin(na)])
    neck_end = shoulder + sk.neck_len * neck_dir
    mid = 0.5 * (shoulder + neck_end) + np.array([-0.04, 0, 0.04]) * sk.neck_len
    add(
        tube(
            [shoulder - 0.15 * sk.neck_len * neck_dir, mid, neck_end],
            [sk.neck_r[0], 0.5 * sum(sk.neck_r), sk.neck_r[1]],
            "neck",
            28,
            32,
        ),
        128,
        256,
    )
    if features.get("mane") == "ridge":  # horse / zebra: a flattened crest along the top of the neck
        up = np.array([-np.sin(na), 0, np.cos(na)])
        a, b = shoulder + 0.75 * sk.neck_r[0] * up, neck_end + 0.8 * sk.neck_r[1] * up
        add(
            tube(
                [a, 0.5 * (a + b) + 0.1 * sk.neck_r[0] * up, b],
                [0.35 * sk.neck_r[0], 0.3 * sk.neck_r[0], 0.25 * sk.neck_r[1]],
                "neck",
                16,
                24,
                squash=0.35,
            ),
            48,
            160,
            "mane",
        )
    return neck_end


def _head(sk: Skeleton, features: dict, neck_end: np.ndarray, add: Add) -> None:
    """The head at the neck's end: skull, snout, eyes, ears, horns or ossicones, a lion's mane."""
    # an ellipsoid pitched down, with a snout in front
    hx_, hy_, hz_ = sk.head
    R = _rot_y(sk.head_pitch)
    fwd = R @ np.array([1.0, 0, 0])
    head_c = neck_end + np.array([0.55 * hx_, 0, 0.45 * hz_]) + 0.2 * hx_ * fwd
    head = ellipsoid([0, 0, 0], [hx_, hy_, hz_], "head", segments=40, rings=28).transformed(R, head_c)
    add(head, 128, 256)
    sn_c = head_c + fwd * hx_ * (0.55 + 0.5 * sk.snout) + R @ np.array([0, 0, -0.25 * hz_])
    snout = ellipsoid([0, 0, 0], [hx_ * sk.snout, hy_ * 0.7, hz_ * 0.65], "head", segments=28, rings=20).transformed(
        R, sn_c
    )
    add(snout, 64, 128, "snout")
    for sy in (1, -1):  # eyes
        eye = head_c + R @ np.array([0.35 * hx_, sy * 0.78 * hy_, 0.3 * hz_])
        add(ellipsoid(eye, [0.16 * hy_] * 3, "head", segments=12, rings=8), 16, 32, "eye")
    ears = features.get("ears", "up")
    for sy in (1, -1):
        base = head_c + R @ np.array([-0.45 * hx_, sy * 0.6 * hy_, 0.7 * hz_])
        _ear(ears, base, sy, R, sk.head, add)
        if features.get("horns"):
            hb = head_c + R @ np.array([-0.3 * hx_, sy * 0.55 * hy_, 0.75 * hz_])
            tip = hb + np.array([0.1 * hx_, sy * features["horns"], 0.6 * features["horns"]])
            add(
                tube(
                    [hb, 0.5 * (hb + tip) + [0, sy * 0.05, 0.0], tip],
                    [0.16 * hy_, 0.11 * hy_, 0.04 * hy_],
                    "head",
                    12,
                    16,
                ),
                32,
                64,
                "horn",
            )
        if features.get("ossicones"):
            ob = head_c + R @ np.array([-0.35 * hx_, sy * 0.35 * hy_, 0.8 * hz_])
            add(capsule(ob, ob + [0, sy * 0.02, 0.55 * hz_], 0.14 * hy_, 0.12 * hy_, "head", 12, 12), 32, 64, "horn")
    if features.get("mane") == "full":  # lion: a shaggy ball of hair behind the head
        add(
            ellipsoid(
                head_c - fwd * 0.45 * hx_ - [0, 0, 0.15 * hz_],
                [0.85 * hx_, 1.6 * hy_, 1.6 * hz_],
                "head",
                segments=40,
                rings=28,
            ),
            128,
            256,
            "mane",
        )


def _ear(ears: str, base: np.ndarray, sy: int, R: np.ndarray, head: tuple[float, float, float], add: Add) -> None:
    """One ear (on side ``sy``) at ``base``, in a style: floppy, round, side, or up (the default)."""
    hx_, hy_, hz_ = head
    if ears == "floppy":
        add(
            ellipsoid(
                base + [0, sy * 0.25 * hy_, -0.5 * hz_],
                [0.3 * hx_, 0.12 * hy_, 0.75 * hz_],
                "head",
                pole="z",
                segments=16,
                rings=12,
            ),
            32,
            64,
            "ear",
        )
    elif ears == "round":
        add(
            ellipsoid(
                base + [0, sy * 0.1 * hy_, 0.2 * hz_],
                [0.12 * hx_, 0.3 * hy_, 0.3 * hz_],
                "head",
                pole="y",
                segments=16,
                rings=12,
            ),
            32,
            64,
            "ear",
        )
    elif ears == "side":
        add(
            ellipsoid(
                base + [0, sy * 0.55 * hy_, -0.1 * hz_],
                [0.2 * hx_, 0.55 * hy_, 0.18 * hz_],
                "head",
                pole="y",
                segments=16,
                rings=12,
            ),
            32,
            64,
            "ear",
        )
    else:
        add(
            capsule(
                base,
                base + R @ np.array([-0.1 * hx_, sy * 0.15 * hy_, 0.75 * hz_]),
                0.2 * hy_,
                0.05 * hy_,
                "head",
                14,
                12,
            ),
            32,
            64,
            "ear",
        )


def _tail(sk: Skeleton, features: dict, zc: float, add: Add) -> None:
    """A curved tube from the rump (and a tuft at its end)."""
    bx, _, bz = sk.body
    ta = np.radians(sk.tail_angle)
    root = np.array([-0.9 * bx, 0, zc + 0.4 * bz])
    d0 = np.array([-np.cos(ta), 0, np.sin(ta)])
    droop = features.get("tail_droop", 0.35)
    pts = [root + 0.5 * bx * np.array([1.0, 0, 0]) * 0.2]
    for k in range(1, 6):
        t = k / 5
        pts.append(root + sk.tail_len * (t * d0 + np.array([0, 0, -droop * t * t])))
    if features.get("tail_taper", True):
        radii = np.linspace(sk.tail_r, sk.tail_r * 0.45, len(pts))
    else:
        radii = np.linspace(sk.tail_r, sk.tail_r * 1.5, len(pts))
    add(tube(pts, radii, "tail", 16, 30), 48, 192)
    if features.get("tuft"):
        add(
            ellipsoid(pts[-1], [2.2 * sk.tail_r] * 2 + [3.2 * sk.tail_r], "tail", pole="z", segments=16, rings=12),
            32,
            64,
            "tuft",
        )


# --- coats ---------------------------------------------------------------------------------


def _fur(noise: Noise3, colour, P: np.ndarray, amount: float = 0.25, scale: float = 9.0) -> np.ndarray:
    """Fur: streaky fine noise (stretched along Z) and soft large-scale tone over ``colour``."""
    c = np.asarray(colour, float)
    fine = noise(P * np.array([1.0, 1.0, 0.3]), scale * 4)
    coarse = noise.fbm(P, scale * 0.35, 3)
    t = 0.55 * fine + 0.45 * coarse
    return np.clip(c * (1 - amount + 2 * amount * t)[..., None], 0, 1)


def _belly(P: np.ndarray, N: np.ndarray, base: np.ndarray, light, amount: float) -> np.ndarray:
    w = np.clip(-N[..., 2] * 1.5 - 0.2, 0, 1) * amount
    return base * (1 - w[..., None]) + np.asarray(light, float) * w[..., None]


def _common(label: str, P, N, noise, coat_rgb, dark) -> np.ndarray | None:
    if label == "eye":
        return np.broadcast_to(np.array([0.04, 0.03, 0.03]), P.shape).copy()
    if label == "hoof":
        return _fur(noise, [0.16, 0.13, 0.11], P, 0.15)
    if label == "horn":
        return (
            _fur(noise, [0.82, 0.76, 0.62], P, 0.1)
            * np.clip(1.05 - 0.4 * (P[..., 2] - P[..., 2].min()), 0.6, 1.0)[..., None]
        )
    return None


def _coat_fn(rng: np.random.Generator, base, paint) -> Coat:
    """Wrap ``paint(label, P, N, noise) -> rgb`` with the shared eye / hoof / horn colours."""
    noise = Noise3(rng)

    def coat(label: str):
        def fn(P: np.ndarray, N: np.ndarray) -> np.ndarray:
            c = _common(label, P, N, noise, base, None)
            return c if c is not None else paint(label, P, N, noise)

        return fn

    return coat


# --- categories ----------------------------------------------------------------------------


def dog(seed: int = 0) -> TexturedShape:
    """A dog: medium body, long legs, raised tail, floppy or pricked ears; coat solid, two-tone
    (black and tan) or white with dark spots."""
    rng = np.random.default_rng([seed, 301])
    sk = _sample(
        rng,
        dict(
            body=((0.62, 0.8), (0.2, 0.26), (0.22, 0.28)),
            leg_len=(0.55, 0.8),
            leg_r=((0.08, 0.1), (0.05, 0.065)),
            neck_len=(0.3, 0.42),
            neck_angle=(45, 60),
            neck_r=((0.15, 0.18), (0.12, 0.14)),
            head=((0.2, 0.26), (0.14, 0.17), (0.15, 0.18)),
            head_pitch=(-5, 10),
            snout=(0.6, 0.9),
            tail_len=(0.4, 0.6),
            tail_angle=(25, 55),
            tail_r=(0.04, 0.055),
        ),
    )
    style = int(rng.integers(3))
    coat_c = np.array([(0.55, 0.36, 0.18), (0.12, 0.1, 0.09), (0.92, 0.9, 0.86)][style]) * rng.uniform(0.85, 1.1)
    tan = np.array([0.72, 0.48, 0.25])
    sites = rng.uniform(-1.5, 1.5, (260, 3))

    def paint(label, P, N, noise):
        c = _fur(noise, coat_c, P, 0.22)
        if style == 1:  # black and tan: tan belly, legs below the knee, snout
            if label in ("leg_lower", "snout"):
                return _fur(noise, tan, P, 0.2)
            return _belly(P, N, c, tan, 0.8)
        if style == 2:  # white with dark spots
            d1, _, _ = voronoi(P, sites)
            spot = np.clip((0.06 - d1) / 0.01, 0, 1)
            return c * (1 - spot[..., None]) + np.array([0.1, 0.09, 0.09]) * spot[..., None]
        if label == "ear":
            return c * 0.6
        return _belly(P, N, c, [0.88, 0.8, 0.66], 0.7)

    return build_animal(
        sk,
        _coat_fn(rng, coat_c, paint),
        "dog",
        seed,
        {"ears": "floppy" if rng.random() < 0.6 else "up", "tail_droop": -0.1},
        rng,
    )


def lion(seed: int = 0) -> TexturedShape:
    """A lion: long, muscular body, big head with a full mane, tail with a dark tuft."""
    rng = np.random.default_rng([seed, 303])
    sk = _sample(
        rng,
        dict(
            body=((0.8, 0.95), (0.26, 0.3), (0.27, 0.32)),
            leg_len=(0.5, 0.65),
            leg_r=((0.11, 0.13), (0.075, 0.09)),
            neck_len=(0.25, 0.35),
            neck_angle=(25, 40),
            neck_r=((0.22, 0.26), (0.18, 0.21)),
            head=((0.24, 0.28), (0.19, 0.22), (0.2, 0.23)),
            head_pitch=(0, 12),
            snout=(0.5, 0.65),
            tail_len=(0.75, 0.95),
            tail_angle=(-10, 15),
            tail_r=(0.035, 0.045),
        ),
    )
    tawny = np.array([0.78, 0.58, 0.32]) * rng.uniform(0.9, 1.08)
    mane = np.array([0.45, 0.27, 0.12]) * rng.uniform(0.7, 1.2)

    def paint(label, P, N, noise):
        if label == "mane":
            return _fur(noise, mane, P, 0.4, 14.0)
        if label == "tuft":
            return _fur(noise, mane * 0.5, P, 0.3)
        if label == "snout":
            return _fur(noise, [0.9, 0.82, 0.68], P, 0.15)
        return _belly(P, N, _fur(noise, tawny, P, 0.18), [0.92, 0.84, 0.68], 0.6)

    return build_animal(
        sk,
        _coat_fn(rng, tawny, paint),
        "lion",
        seed,
        {"ears": "round", "mane": "full", "tuft": True, "tail_droop": 0.45},
        rng,
    )


def cow(seed: int = 0) -> TexturedShape:
    """A cow: heavy body, short thick legs, horns, hooves; white coat with black or brown spots."""
    rng = np.random.default_rng([seed, 302])
    sk = _sample(
        rng,
        dict(
            body=((0.82, 0.95), (0.34, 0.4), (0.34, 0.4)),
            leg_len=(0.5, 0.62),
            leg_r=((0.12, 0.14), (0.075, 0.09)),
            neck_len=(0.22, 0.3),
            neck_angle=(15, 30),
            neck_r=((0.26, 0.3), (0.19, 0.22)),
            head=((0.27, 0.32), (0.17, 0.2), (0.17, 0.2)),
            head_pitch=(15, 30),
            snout=(0.45, 0.6),
            tail_len=(0.6, 0.75),
            tail_angle=(-75, -60),
            tail_r=(0.03, 0.04),
        ),
    )
    white = np.array([0.94, 0.92, 0.88])
    spot = np.array([0.1, 0.09, 0.09]) if rng.random() < 0.6 else np.array([0.45, 0.25, 0.13])
    coverage = rng.uniform(0.35, 0.55)
    freq = rng.uniform(1.6, 2.6)

    def paint(label, P, N, noise):
        if label == "snout":
            return _fur(noise, [0.86, 0.63, 0.6], P, 0.1)
        if label in ("tuft",):
            return _fur(noise, spot, P, 0.2)
        n = noise.fbm(P, freq, 4)
        thr = 0.5 + 0.25 * (0.45 - coverage)
        m = np.clip((n - thr) / 0.015, 0, 1)
        base = white * (1 - m[..., None]) + spot * m[..., None]
        return np.clip(base * (0.92 + 0.14 * noise(P, 30.0))[..., None], 0, 1)

    return build_animal(
        sk,
        _coat_fn(rng, white, paint),
        "cow",
        seed,
        {"ears": "side", "horns": float(rng.uniform(0.08, 0.14)), "hooves": True, "tuft": True, "tail_droop": 0.1},
        rng,
    )


def giraffe(seed: int = 0) -> TexturedShape:
    """A giraffe: short sloping body, very long legs and neck, small head with ossicones;
    polygonal brown patches separated by cream lines (a 3D Voronoi pattern)."""
    rng = np.random.default_rng([seed, 304])
    sk = _sample(
        rng,
        dict(
            body=((0.6, 0.72), (0.22, 0.26), (0.27, 0.32)),
            leg_len=(1.15, 1.4),
            leg_r=((0.085, 0.1), (0.045, 0.055)),
            neck_len=(1.2, 1.5),
            neck_angle=(58, 70),
            neck_r=((0.17, 0.2), (0.08, 0.1)),
            head=((0.22, 0.26), (0.1, 0.12), (0.11, 0.13)),
            head_pitch=(15, 35),
            snout=(0.55, 0.7),
            tail_len=(0.55, 0.7),
            tail_angle=(-70, -55),
            tail_r=(0.025, 0.03),
        ),
    )
    patch = np.array([0.62, 0.36, 0.14]) * rng.uniform(0.8, 1.1)
    cream = np.array([0.93, 0.86, 0.68])
    n_sites = int(rng.integers(500, 800))
    sites = rng.uniform([-1.0, -0.4, 0.0], [2.0, 0.4, 3.6], (n_sites, 3))
    line = rng.uniform(0.018, 0.03)
    tone = rng.uniform(0.8, 1.15, n_sites)

    def paint(label, P, N, noise):
        if label in ("snout", "ear"):
            return _fur(noise, cream * 0.95, P, 0.12)
        if label == "tuft":
            return _fur(noise, [0.12, 0.1, 0.08], P, 0.2)
        d1, d2, idx = voronoi(P + 0.04 * (noise(P, 6.0)[..., None] - 0.5), sites)
        m = np.clip((d2 - d1 - line) / 0.01, 0, 1)
        col = patch * tone[idx][..., None]
        low = np.clip((0.45 - P[..., 2]) / 0.2, 0, 1)  # pale lower legs
        m = m * (1 - low)
        out = cream * (1 - m[..., None]) + col * m[..., None]
        return np.clip(out * (0.95 + 0.1 * noise(P, 25.0))[..., None], 0, 1)

    return build_animal(
        sk,
        _coat_fn(rng, cream, paint),
        "giraffe",
        seed,
        {"ears": "side", "ossicones": True, "hooves": True, "tuft": True, "tail_droop": 0.05},
        rng,
    )


def _equine(rng: np.random.Generator) -> Skeleton:
    return _sample(
        rng,
        dict(
            body=((0.72, 0.85), (0.24, 0.28), (0.28, 0.33)),
            leg_len=(0.85, 1.0),
            leg_r=((0.1, 0.12), (0.05, 0.06)),
            neck_len=(0.6, 0.75),
            neck_angle=(40, 55),
            neck_r=((0.2, 0.24), (0.12, 0.14)),
            head=((0.3, 0.36), (0.11, 0.13), (0.13, 0.15)),
            head_pitch=(40, 60),
            snout=(0.55, 0.7),
            tail_len=(0.6, 0.8),
            tail_angle=(-55, -35),
            tail_r=(0.06, 0.08),
        ),
    )


def horse(seed: int = 0) -> TexturedShape:
    """A horse: long legs with hooves, arched neck with a mane, long pitched head, full tail;
    coat bay, chestnut, black or dappled grey, with white socks on some seeds."""
    rng = np.random.default_rng([seed, 305])
    sk = _equine(rng)
    style = int(rng.integers(4))
    coat_c = np.array([(0.45, 0.25, 0.12), (0.62, 0.3, 0.12), (0.1, 0.09, 0.09), (0.72, 0.72, 0.7)][style])
    mane_c = np.array([0.08, 0.07, 0.06]) if style != 1 else np.array([0.5, 0.22, 0.08])
    socks = rng.random() < 0.5

    def paint(label, P, N, noise):
        if label in ("mane", "tail"):
            return _fur(noise, mane_c, P * np.array([1, 1, 0.2]), 0.35, 14.0)
        c = _fur(noise, coat_c, P, 0.15)
        if style == 3:  # dapples
            d = noise.fbm(P, 5.0, 3)
            c = c * (0.8 + 0.4 * np.clip((d - 0.45) / 0.1, 0, 1))[..., None]
        if label == "leg_lower" and socks:
            w = np.clip((0.3 - P[..., 2]) / 0.05, 0, 1)
            c = c * (1 - w[..., None]) + np.array([0.93, 0.92, 0.9]) * w[..., None]
        if label == "snout":
            c = c * 0.7
        return c

    return build_animal(
        sk,
        _coat_fn(rng, coat_c, paint),
        "horse",
        seed,
        {"ears": "up", "mane": "ridge", "hooves": True, "tail_droop": 0.2, "tail_taper": False, "chest": True},
        rng,
    )


def zebra(seed: int = 0) -> TexturedShape:
    """A zebra: the horse skeleton, stockier; black and white stripes (vertical on the body
    and neck, horizontal on the legs) with a striped ridge mane and a tufted tail."""
    rng = np.random.default_rng([seed, 306])
    sk = _equine(rng)
    sk = Skeleton(**{**sk.__dict__, "leg_len": sk.leg_len * 0.85, "tail_r": sk.tail_r * 0.45})
    period = rng.uniform(0.09, 0.13)
    duty = rng.uniform(0.4, 0.55)
    black = np.array([0.07, 0.07, 0.07])
    white = np.array([0.95, 0.94, 0.9])

    def paint(label, P, N, noise):
        w = 0.06 * (noise.fbm(P, 2.0, 3) - 0.5)
        if label in ("leg_lower", "leg_upper", "tail"):
            coord = P[..., 2] + w
        elif label in ("neck", "mane", "head", "ear"):
            coord = P[..., 0] * 0.7 - P[..., 2] * 0.7 + w
        elif label == "snout":
            return _fur(noise, black * 1.5, P, 0.1)
        elif label == "tuft":
            return _fur(noise, black, P, 0.1)
        else:
            coord = P[..., 0] + 0.25 * np.abs(P[..., 1]) + w
        s = stripes(coord, period, duty, 0.12)
        belly = np.clip(-N[..., 2] * 2 - 1.2, 0, 1) if label == "body" else 0.0
        s = s * (1 - belly)
        return black * s[..., None] + white * (1 - s[..., None])

    return build_animal(
        sk,
        _coat_fn(rng, white, paint),
        "zebra",
        seed,
        {"ears": "up", "mane": "ridge", "hooves": True, "tuft": True, "tail_droop": 0.15, "chest": True},
        rng,
    )


def tiger(seed: int = 0) -> TexturedShape:
    """A tiger: the big-cat skeleton without a mane, orange coat with broken black stripes,
    white belly and muzzle, a ringed tail."""
    rng = np.random.default_rng([seed, 307])
    sk = _sample(
        rng,
        dict(
            body=((0.85, 1.0), (0.25, 0.29), (0.25, 0.29)),
            leg_len=(0.42, 0.55),
            leg_r=((0.11, 0.13), (0.075, 0.085)),
            neck_len=(0.22, 0.3),
            neck_angle=(20, 32),
            neck_r=((0.2, 0.23), (0.17, 0.19)),
            head=((0.22, 0.25), (0.18, 0.2), (0.17, 0.19)),
            head_pitch=(0, 10),
            snout=(0.45, 0.6),
            tail_len=(0.8, 1.0),
            tail_angle=(-5, 15),
            tail_r=(0.04, 0.05),
        ),
    )
    orange = np.array([0.88, 0.45, 0.1]) * rng.uniform(0.9, 1.05)
    period = rng.uniform(0.11, 0.16)

    def paint(label, P, N, noise):
        base = _fur(noise, orange, P, 0.15)
        if label == "snout":
            base = _fur(noise, [0.93, 0.9, 0.84], P, 0.1)
        if label in ("leg_lower", "leg_upper", "tail", "tuft"):
            coord = P[..., 2] if label != "tail" else P[..., 0]
        else:
            coord = P[..., 0]
        warp = 0.08 * (noise.fbm(P, 2.5, 3) - 0.5)
        s = stripes(coord + warp, period, 0.3, 0.15) * np.clip((noise(P, 5.0) - 0.3) / 0.1, 0, 1)
        base = _belly(P, N, base, [0.95, 0.93, 0.88], 0.9)
        return base * (1 - s[..., None]) + np.array([0.06, 0.05, 0.05]) * s[..., None]

    return build_animal(sk, _coat_fn(rng, orange, paint), "tiger", seed, {"ears": "round", "tail_droop": 0.35}, rng)
