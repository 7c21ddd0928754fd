"""Scene files and data sets (knows nothing of torch modules).

The main entry points, importable from here (loaded on first use):

* :class:`Scene` (``scene.py``): load and validate an MVSNet-layout scene folder;
* :class:`SceneDataset`, :class:`DTUTrainDataset`, :class:`BlendedMVSDataset`
  (``datasets.py``): torch data sets producing the project's item dict;
* :func:`import_colmap`, :func:`import_middlebury` (``importers/``): convert to the layout;
* file IO: ``cams.py`` (read_cam, write_cam), ``pairs.py`` (read_pairs, write_pairs),
  ``pfm.py`` (read_pfm, write_pfm), ``images.py`` (read_image, read_mask, read_depth,
  plan_image).
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "Scene": "aramvs.data.scene", "View": "aramvs.data.scene",
    "SceneDataset": "aramvs.data.datasets", "item_image": "aramvs.data.datasets", "item_views": "aramvs.data.datasets",
    "DTUTrainDataset": "aramvs.data.dtu",
    "BlendedMVSDataset": "aramvs.data.blendedmvs",
    "import_colmap": "aramvs.data.importers.colmap", "import_middlebury": "aramvs.data.importers.middlebury",
    "Camera": "aramvs.data.cams", "read_cam": "aramvs.data.cams", "write_cam": "aramvs.data.cams",
    "read_pairs": "aramvs.data.pairs", "write_pairs": "aramvs.data.pairs",
    "read_pfm": "aramvs.data.pfm", "write_pfm": "aramvs.data.pfm",
    "read_image": "aramvs.data.images", "read_mask": "aramvs.data.images", "read_depth": "aramvs.data.images",
    "plan_image": "aramvs.data.images", "ImagePlan": "aramvs.data.images",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'aramvs.data' has no attribute {name!r}")
