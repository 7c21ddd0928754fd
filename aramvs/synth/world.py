"""The cluttered synthetic world: scene families built to transfer to photographs.

Families (``SynthConfig.family``):

* ``"objects"`` - a DTU-like object ring: 6-18 objects of mixed kinds and sizes (thin parts,
  concavities, stacks, occlusions) on a table, a relief or a floor, often with walls or far
  planes behind, seen from one to three rings of cameras looking at the cluster.
* ``"room"`` - a furnished room (furniture, clutter on tables, posters, rugs) seen along a
  hand-held trajectory that walks through the room, turning and pitching as people do.
* ``"outdoor"`` - a street or plaza of buildings, trees, cars, fences and rocks on uneven
  ground with far planes, seen from a walk at eye height or a drone orbit.
* ``"weak"`` - the object ring with mostly weakly textured, often glossy surfaces.

Every family draws its scene scale log-uniformly from ``SynthConfig.scale_range`` (the
scene's extent in scene units, 0.3 to 50 by default), its field of view from ``fov_range``,
its light (direction, colour, ambient level, shadows), and its materials: procedural
patterns, photographic textures (``photo_fraction``), weak texture (``weak_fraction``) and
view-dependent highlights (``specular_fraction``). All draws come from the config's seed.
"""
from __future__ import annotations

from aramvs.synth import meshes as M
from aramvs.synth.config import WORLD_FAMILIES, SynthConfig
from aramvs.synth.world_cameras import clear_cameras, walk_cameras
from aramvs.synth.world_common import Builder
from aramvs.synth.world_looks import world_light, world_material, world_materials
from aramvs.synth.world_objects import objects_scene
from aramvs.synth.world_outdoor import outdoor_scene
from aramvs.synth.world_room import room_scene

__all__ = ["WORLD_FAMILIES", "build_world", "walk_cameras", "world_light", "world_material"]


def build_world(cfg: SynthConfig, rng: dict, photos) -> tuple:
    """(builder, materials, cameras, light, scale) of a world family scene."""
    b = Builder()
    shadow = None
    if cfg.family in ("objects", "weak"):
        draw, scale = objects_scene(cfg, rng, b)
    elif cfg.family == "room":
        draw, scale = room_scene(cfg, rng, b)
        shadow = 0.15 * scale  # the ceiling would shade everything: contact shadows only
    elif cfg.family == "outdoor":
        draw, scale = outdoor_scene(cfg, rng, b)
    else:
        raise ValueError(f"not a world family: {cfg.family!r}")
    cams = clear_cameras(cfg, M.merge(b.meshes), draw)
    mats = world_materials(rng["materials"], cfg, b.objects, photos)
    light = world_light(rng["materials"], cfg, outdoor=cfg.family == "outdoor", shadow_distance=shadow)
    return b, mats, cams, light, scale
