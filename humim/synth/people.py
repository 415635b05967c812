"""People who are not the tracked model: body shapes, clothes, skin tones.

A :class:`Person` is a :class:`~humim.body.BodyShape` (height, segment lengths and limb girths as
factors of the URDF's own body) and an :class:`Appearance` (clothes: patterns, colours, fit and
drawing style; skin and hair). :data:`PRESETS` is a documented list of people (the model itself,
short, tall, slim, broad, long and short arms, long legs, loose clothes, ellipsoid style) and
:func:`random_person` draws one from a seed: height 1.50-1.95 m (the models are 1.75 m), every
segment length within +-10 %, limb girths within +-30 %, tight or loose clothes, capsules or
ellipsoids, a plaid, striped or plain shirt and one of six skin tones.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..body import GIRTHS, SEGMENTS, BodyShape
from ..exceptions import InvalidParameter
from .render import DEFAULT_MATERIALS, HAIR, SKIN, Material, Outfit

#: Height of the bundled models [m] (scripts/make_upper_body_urdf.py): BodyShape.scale = height / this.
MODEL_HEIGHT = 1.75
#: Heights drawn by :func:`random_person` [m].
HEIGHT_RANGE = (1.50, 1.95)
#: Segment length factors and limb girth factors drawn by :func:`random_person`.
LENGTH_RANGE = (0.90, 1.10)
GIRTH_RANGE = (0.70, 1.30)

#: Skin tones, light to dark (BGR 0-255): illustrative sRGB values spanning Fitzpatrick types I-VI;
#: tone 3 is the renderer's default skin.
SKIN_TONES: tuple[tuple[float, float, float], ...] = (
    (182.0, 208.0, 244.0),
    (150.0, 184.0, 229.0),
    SKIN,
    (80.0, 115.0, 170.0),
    (55.0, 80.0, 120.0),
    (38.0, 52.0, 80.0),
)
#: Hair colours drawn by :func:`random_person` (BGR): black, dark brown, brown, blond, grey, auburn.
HAIR_COLOURS: tuple[tuple[float, float, float], ...] = (
    (25.0, 25.0, 30.0), HAIR, (40.0, 70.0, 110.0), (90.0, 170.0, 210.0), (160.0, 160.0, 165.0), (30.0, 60.0, 140.0))
#: Shirt patterns by their everyday names -> :class:`~humim.synth.render.Material` patterns.
SHIRTS = {"plaid": "checks", "stripes": "stripes", "plain": "plain"}


@dataclass(frozen=True)
class Appearance:
    """What a person wears and looks like (the body's shape is the :class:`~humim.body.BodyShape`).

    Attributes:
        top: the shirt (torso, upper arms; the forearms too unless ``forearm`` is given).
        forearm: the forearms' cloth (the default: a knit with rings), or None for the shirt's.
        trousers: pelvis and legs.
        shoes: feet.
        skin: skin colour, BGR 0-255 (face, neck, hands).
        hair: hair colour, BGR 0-255.
        outfit: fit (tight / loose) and drawing style (capsules / ellipsoids).
    The default is exactly the renderer's :data:`~humim.synth.render.DEFAULT_MATERIALS`, tight capsules.
    """

    top: Material = DEFAULT_MATERIALS["shirt"]
    forearm: Material | None = DEFAULT_MATERIALS["forearm"]
    trousers: Material = DEFAULT_MATERIALS["trousers"]
    shoes: Material = DEFAULT_MATERIALS["shoes"]
    skin: tuple[float, float, float] = SKIN
    hair: tuple[float, float, float] = HAIR
    outfit: Outfit = field(default_factory=Outfit)

    def materials(self) -> dict[str, Material]:
        """Part name -> material for :class:`~humim.synth.render.Renderer` (its ``appearance``)."""
        out = dict(DEFAULT_MATERIALS)
        out.update(shirt=self.top, sleeve=self.top, forearm=self.forearm or self.top, trousers=self.trousers,
                   shoes=self.shoes)
        if tuple(self.skin) != SKIN or tuple(self.hair) != HAIR:
            skin = tuple(float(c) for c in self.skin)
            hand = tuple(float(c * f) for c, f in zip(skin, (0.93, 0.93, 0.966), strict=True))  # as the default's
            out.update(skin=Material(skin, "noise", skin, 0.05, 0.04), hand=Material(hand, "noise", skin, 0.05, 0.05),
                       head=Material(skin, "face", tuple(float(c) for c in self.hair), 0.05, 0.03))
        return out

    def with_options(self, *, fit: str | None = None, style: str | None = None, shirt: str | None = None,
                     skin: int | None = None, looseness: float | None = None) -> Appearance:
        """A copy with the fit, drawing style, shirt pattern (:data:`SHIRTS`) or skin tone (1-6) replaced."""
        out = self
        if fit is not None or style is not None or looseness is not None:
            o = self.outfit
            out = replace(out, outfit=Outfit(fit or o.fit, o.looseness if looseness is None else looseness,
                                             style or o.style))
        if shirt is not None:
            if shirt not in SHIRTS:
                raise InvalidParameter(f"shirt must be one of {', '.join(SHIRTS)}, got {shirt!r}")
            t = out.top
            out = replace(out, top=Material(t.color, SHIRTS[shirt], t.color2, t.period, t.noise),
                          forearm=None if shirt != "plaid" or out.forearm is None else out.forearm)
        if skin is not None:
            if isinstance(skin, bool) or not isinstance(skin, int) or not 1 <= skin <= len(SKIN_TONES):
                raise InvalidParameter(f"skin tone must be 1..{len(SKIN_TONES)} (light to dark), got {skin!r}")
            out = replace(out, skin=SKIN_TONES[skin - 1])
        return out


@dataclass(frozen=True)
class Person:
    """A rendered person: a body (factors of the URDF's own) and an appearance.

    Attributes:
        body: the body shape (``BodyShape()`` is the model's own body).
        appearance: clothes, skin, fit and style.
        description: one line saying what differs from the model.
    """

    body: BodyShape = field(default_factory=BodyShape)
    appearance: Appearance = field(default_factory=Appearance)
    description: str = "the tracked model itself"

    @property
    def height_m(self) -> float:
        """Standing height [m] of this body on the bundled models (``scale`` x 1.75 m)."""
        return MODEL_HEIGHT * self.body.scale


def _cloth(pattern: str, color: tuple[float, float, float], color2: tuple[float, float, float],
           period: float = 0.05, noise: float = 0.07) -> Material:
    return Material(color, pattern, color2, period, noise)


def _h(height_m: float) -> float:
    return height_m / MODEL_HEIGHT


#: The people of benchmarks/model_mismatch.py (and ``humim synth --body-preset NAME``).
PRESETS: dict[str, Person] = {
    "model": Person(),
    "short": Person(
        BodyShape(_h(1.50)),
        Appearance(top=_cloth("stripes", (60.0, 60.0, 170.0), (215.0, 215.0, 215.0), 0.04), forearm=None,
                   skin=SKIN_TONES[4]),
        "1.50 m tall, otherwise the model's proportions; striped shirt, darker skin"),
    "tall": Person(
        BodyShape(_h(1.95)),
        Appearance(top=_cloth("plain", (70.0, 130.0, 60.0), (70.0, 130.0, 60.0)), forearm=None,
                   skin=SKIN_TONES[1]),
        "1.95 m tall, otherwise the model's proportions; plain green shirt"),
    "slim": Person(
        BodyShape(_h(1.72), {"shoulder_width": 0.92, "hip_width": 0.94},
                  {"trunk": 0.75, "arm": 0.72, "leg": 0.75, "head": 0.95}),
        Appearance(top=_cloth("checks", (40.0, 40.0, 120.0), (190.0, 220.0, 230.0), 0.06), skin=SKIN_TONES[3]),
        "slim: girths 0.72-0.75, shoulders 8 % narrower; red plaid"),
    "broad": Person(
        BodyShape(_h(1.80), {"shoulder_width": 1.10, "hip_width": 1.08, "trunk": 1.03},
                  {"trunk": 1.30, "arm": 1.25, "leg": 1.22, "head": 1.05}),
        Appearance(top=_cloth("plain", (120.0, 110.0, 105.0), (120.0, 110.0, 105.0)), forearm=None),
        "broad: girths 1.22-1.30, shoulders 10 % wider; plain grey shirt"),
    "long_arms": Person(
        BodyShape(1.0, {"upper_arm": 1.10, "forearm": 1.10, "hand": 1.05}),
        Appearance(top=_cloth("stripes", (150.0, 70.0, 30.0), (230.0, 230.0, 230.0), 0.03), forearm=None,
                   skin=SKIN_TONES[0]),
        "arms 10 % longer; blue stripes"),
    "short_arms": Person(
        BodyShape(1.0, {"upper_arm": 0.90, "forearm": 0.90, "hand": 0.95}),
        Appearance(top=_cloth("checks", (60.0, 110.0, 40.0), (200.0, 200.0, 160.0), 0.045), skin=SKIN_TONES[5]),
        "arms 10 % shorter; green plaid, darkest skin"),
    "long_legs": Person(
        BodyShape(_h(1.78), {"thigh": 1.08, "shank": 1.08, "trunk": 0.93}),
        Appearance(top=_cloth("plain", (40.0, 150.0, 200.0), (40.0, 150.0, 200.0)), forearm=None),
        "legs 8 % longer, trunk 7 % shorter; plain yellow shirt"),
    "loose": Person(
        BodyShape(_h(1.70), {}, {"arm": 0.9, "leg": 0.9}),
        Appearance(top=_cloth("plain", (110.0, 60.0, 120.0), (110.0, 60.0, 120.0)), forearm=None,
                   trousers=_cloth("noise", (70.0, 70.0, 70.0), (90.0, 90.0, 90.0), 0.02, 0.1),
                   outfit=Outfit("loose", 0.35)),
        "loose clothes (35 % wider, flared, sagging and swinging sleeves and trouser legs)"),
    "ellipsoids": Person(
        BodyShape(_h(1.68), {"shoulder_width": 0.95}, {"arm": 1.1, "trunk": 1.1}),
        Appearance(top=_cloth("checks", (50.0, 50.0, 160.0), (40.0, 40.0, 40.0), 0.07, 0.05), forearm=None,
                   skin=SKIN_TONES[1], outfit=Outfit(style="ellipsoids")),
        "drawn as ellipsoids in a red-black plaid shirt, as another renderer would"),
}


def person_preset(name: str) -> Person:
    """A person of :data:`PRESETS`; InvalidParameter listing them for another name."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InvalidParameter(f"unknown body preset {name!r}; presets: {', '.join(PRESETS)}") from None


def _colour(rng: np.random.Generator, s: tuple[float, float], v: tuple[float, float]) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(float(rng.uniform()), float(rng.uniform(*s)), float(rng.uniform(*v)))
    return (255.0 * b, 255.0 * g, 255.0 * r)


def random_person(seed: int) -> Person:
    """A person drawn from ``seed`` (see the module docstring for the ranges); the same seed, the same person."""
    rng = np.random.default_rng([int(seed), 0x9E0])
    scale = float(rng.uniform(*HEIGHT_RANGE)) / MODEL_HEIGHT
    lengths = {s: round(float(rng.uniform(*LENGTH_RANGE)), 3) for s in SEGMENTS}
    girths = {g: round(float(rng.uniform(*GIRTH_RANGE)), 3) for g in GIRTHS}
    body = BodyShape(round(scale, 4), lengths, girths)
    shirt = str(rng.choice(list(SHIRTS)))
    c1 = _colour(rng, (0.3, 0.9), (0.3, 0.85))
    c2 = _colour(rng, (0.0, 0.3), (0.6, 0.95)) if shirt != "plain" else c1
    top = _cloth(SHIRTS[shirt], c1, c2, float(rng.uniform(0.03, 0.07)))
    trousers = _cloth("noise", _colour(rng, (0.2, 0.7), (0.15, 0.45)), _colour(rng, (0.2, 0.6), (0.2, 0.5)),
                      0.02, 0.12)
    outfit = Outfit("loose" if rng.uniform() < 0.4 else "tight", round(float(rng.uniform(0.15, 0.4)), 3),
                    "ellipsoids" if rng.uniform() < 0.25 else "capsules")
    skin = SKIN_TONES[int(rng.integers(len(SKIN_TONES)))]
    hair = HAIR_COLOURS[int(rng.integers(len(HAIR_COLOURS)))]
    looks = Appearance(top=top, forearm=None, trousers=trousers, skin=skin, hair=hair, outfit=outfit)
    desc = (f"random person {seed}: {MODEL_HEIGHT * scale:.2f} m, {shirt} shirt, {outfit.fit} clothes, "
            f"{outfit.style}, skin tone {SKIN_TONES.index(skin) + 1}")
    return Person(body, looks, desc)


def person_to_json(person: Person) -> dict[str, Any]:
    """JSON-friendly description of a person (for synth.json)."""
    from dataclasses import asdict

    return {"description": person.description, "height_m": round(person.height_m, 4),
            "body": person.body.to_json(), "appearance": asdict(person.appearance)}


__all__ = ["Appearance", "Person", "PRESETS", "SKIN_TONES", "person_preset", "person_to_json", "random_person"]
