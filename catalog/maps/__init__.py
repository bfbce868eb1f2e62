"""Offline HTML maps of policies and missions for field engineers: one self-contained file, no
tile server, no CDN, opened on a laptop in the field before a deployment. Presentation only:
it reads policy datasets and draws them.

- :mod:`catalog.maps.geometry`: mask outlines, the controller's regions L/D (the one definition
  of :mod:`hardware.regions`), bearing arrows sized to the channel; map metres, ``[iy, ix]``.
- :mod:`catalog.maps.svg`: the SVG layers (``<g>`` with ``class="layer <type>"``; ids ``<type>``
  in a policy map and ``p<i>-<type>`` per policy in a mission map), bottom to top: ``water``
  (light blue); ``danger`` = D (red) and ``target`` = L (green), cell-exact; ``mask-avoid``
  (land / unselected branch, opaque grey: the controller's D covers land too, and land must not
  read as danger); the target outlines ``mask-t_shore``, ``mask-t_center`` (dashed, unfilled);
  ``bearing`` arrows (subsampled); optional ``tracks``.
- :mod:`catalog.maps.furniture`: scale bar (``#scale-bar``), true-north arrow (``#north-arrow``),
  easting/northing ticks in whole metres (``#coordinates``) and the lon/lat fit of the cursor
  readout.
- :mod:`catalog.maps.page`: the page (``templates/map.css``, ``templates/map.js`` inlined):
  checkboxes toggle layer types, a mission map shows one policy at a time with a selector, the
  cursor's easting/northing and lon/lat show in the legend, and a URL fragment
  ``#hide=danger,bearing&policy=1&where=SX,SY`` opens it in that state.

Bearings are compass degrees (0 = north, 90 = east).
"""

from .geometry import arrow_cells, bearing_arrows, mask_rings, policy_regions
from .page import mission_map, policy_map

__all__ = ["arrow_cells", "bearing_arrows", "mask_rings", "mission_map", "policy_map", "policy_regions"]
