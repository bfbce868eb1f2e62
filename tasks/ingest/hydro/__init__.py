"""The independent truth: a 2-D shallow-water model (ANUGA) of a region's water polygon.

``settings`` (the region config's ``hydro:`` section, no ANUGA), ``mesh`` (domain polygon with
tagged open sections), ``bathymetry`` (bed from the cross-section assumption per reach),
``forcing`` (discharge and tide boundaries, wind stress), ``run`` (one cached model run to a
``.sww``). Read ``docs/hydro.md``.
"""
