"""Materials and light of the cluttered world (:mod:`aramvs.synth.world`): procedural,
photographic, weak and glossy surfaces; a tinted key light, coloured ambient, shadows."""
from __future__ import annotations

import math

import numpy as np

from aramvs.synth.config import SynthConfig
from aramvs.synth.render import Light
from aramvs.synth.textures import Material, random_material, weak_material
from aramvs.synth.world_common import loguniform

__all__ = ["world_light", "world_material", "world_materials"]


def world_material(rng: np.random.Generator, cfg: SynthConfig, size: float, photos, *, weak: bool,
                   glossy: bool) -> Material:
    """A material for an object of characteristic length ``size``.

    Args:
        photos: the :class:`~aramvs.synth.photos.PhotoTextures` (None: procedural only).
        weak: a nearly uniform surface (faint texture, no photo).
        glossy: add a Blinn-Phong highlight.
    """
    feature = size * loguniform(rng, 0.04, 0.25)
    if weak:
        m = weak_material(rng, feature_size=feature * 3, strength=float(rng.uniform(0.0, 2.0 * cfg.weak_strength)))
        fields = m.to_dict()
    else:
        pats = ("fbm", "stripes", "checker", "marble", "cells")
        m = random_material(rng, feature_size=feature, strength=float(rng.uniform(*cfg.texture_strength)),
                            variation=float(cfg.strength_variation * rng.uniform(0.0, 1.0)), patterns=pats,
                            octaves=cfg.octaves, saturation=float(rng.uniform(0.2, 0.8)))
        fields = m.to_dict()
        if photos is not None and rng.random() < cfg.photo_fraction:
            layer = int(rng.integers(photos.count))
            fields.update(tex_id=layer, tex_freq=round(1.0 / (size * loguniform(rng, 0.3, 2.5)), 9),
                          tex_rgb=bool(photos.rgb[layer] and rng.random() < 0.8),
                          tex_amount=round(float(rng.uniform(0.65, 1.0)), 6))
    if glossy:
        fields.update(specular=round(float(rng.uniform(0.1, 0.9)), 6),
                      shininess=round(loguniform(rng, 8.0, 200.0), 6))
    return Material(**fields)


def world_materials(rng: np.random.Generator, cfg: SynthConfig, objects: list[dict], photos) -> list[Material]:
    """One material per object; ``objects[i]["weak"]`` and ``["glossy"]`` record the draws."""
    mats = []
    for o in objects:
        weak = bool(rng.random() < cfg.weak_fraction) and o["role"] != "far"
        glossy = bool(rng.random() < cfg.specular_fraction) and o["role"] == "object"
        o["weak"], o["glossy"] = weak, glossy
        mats.append(world_material(rng, cfg, o["size"], photos, weak=weak, glossy=glossy))
    return mats


def world_light(rng: np.random.Generator, cfg: SynthConfig, *, outdoor: bool = False,
                shadow_distance: float | None = None) -> Light:
    """Key light from the upper hemisphere, tinted; coloured ambient; usually shadows."""
    az, el = rng.uniform(0, 2 * np.pi), math.radians(rng.uniform(20.0, 80.0))
    d = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
    warm = float(rng.uniform(-1.0, 1.0))
    color = tuple(round(c, 6) for c in (1.0 + 0.12 * warm, 1.0, 1.0 - 0.18 * warm))
    tint = float(rng.uniform(-1.0, 1.0))
    sky = tuple(round(c, 6) for c in (1.0 - 0.1 * tint, 1.0, 1.0 + 0.12 * tint))
    if outdoor:
        bottom = tuple(round(float(x), 6) for x in rng.uniform(0.55, 0.8, 3))
        top = tuple(round(float(x), 6) for x in (rng.uniform(0.35, 0.6), rng.uniform(0.55, 0.75), rng.uniform(0.8, 1.0)))
    else:
        g = float(rng.uniform(0.0, 0.35)) if rng.random() < 0.6 else 0.0
        bottom = (round(g, 6),) * 3
        top = tuple(round(min(1.0, g * float(rng.uniform(0.8, 1.6))), 6) for _ in range(3))
    return Light(direction=tuple(round(c, 9) for c in d), ambient=round(float(rng.uniform(0.15, 0.55)), 6),
                 shading=True, shadows=bool(rng.random() < 0.85), background=bottom, background_top=top,
                 color=color, sky=sky, shadow_distance=shadow_distance)
