"""The solve grid: one definition of georeference and axis order, imported everywhere.

Conventions (fixed project-wide):
- coordinates are metres in a projected CRS (an EPSG code, e.g. ``EPSG:32610``);
- solver arrays are ``[iy, ix]`` with **y increasing with the row index** (cartesian);
- GIS rasters (GeoTIFF, rasterio) run **north to south** (row 0 = north).

The conversion between the two orientations happens only in :meth:`Grid.to_raster` and
:meth:`Grid.from_raster`, at the edge where rasters are read or written.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hardware.policy_attrs import grid_attrs


@dataclass(frozen=True)
class Grid:
    """A regular grid of square-or-rectangular cells.

    ``x0``/``y0`` are the west/south edges of the grid (metres), ``dx``/``dy`` the cell sizes
    (metres), ``nx``/``ny`` the number of columns/rows, ``crs`` an ``EPSG:nnnn`` string.
    """

    crs: str
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        if not (self.dx > 0 and self.dy > 0):
            raise ValueError(f"grid spacing must be positive, got dx={self.dx}, dy={self.dy}")
        if self.nx < 1 or self.ny < 1:
            raise ValueError(f"grid shape must be at least 1x1, got ny={self.ny}, nx={self.nx}")
        if not str(self.crs).upper().startswith("EPSG:"):
            raise ValueError(f"grid crs must be an 'EPSG:nnnn' code, got {self.crs!r}")

    @classmethod
    def from_bounds(
        cls, bounds: tuple[float, float, float, float], resolution: float, crs: str
    ) -> "Grid":
        """Smallest grid covering ``bounds`` = (xmin, ymin, xmax, ymax) in metres, with its
        origin snapped to a multiple of ``resolution`` (so grids of one region line up)."""
        if not resolution > 0:
            raise ValueError(f"resolution must be positive (metres), got {resolution}")
        xmin, ymin, xmax, ymax = bounds
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds must have xmax > xmin and ymax > ymin, got {bounds}")
        x0 = math.floor(xmin / resolution) * resolution
        y0 = math.floor(ymin / resolution) * resolution
        nx = int(math.ceil((xmax - x0) / resolution - 1e-9))
        ny = int(math.ceil((ymax - y0) / resolution - 1e-9))
        return cls(str(crs).upper(), float(x0), float(y0), float(resolution), float(resolution), nx, ny)

    @classmethod
    def inside_bounds(
        cls, bounds: tuple[float, float, float, float], resolution: float, crs: str
    ) -> "Grid":
        """Largest grid inside ``bounds`` = (xmin, ymin, xmax, ymax) metres whose origin is a
        multiple of ``resolution`` (so grids of one region line up, as in :meth:`from_bounds`).

        Why: a region's configured bounds are the extent its forecast must cover; the covering
        grid of :meth:`from_bounds` overshoots by up to one cell wherever the extent is not a
        multiple of the cell size (3, 7, 9, 12, 30 m on a 1100 x 4000 m region), and water cells
        out there lie outside the forecast. Every cell of this grid lies inside ``bounds``, so
        every cell centre is at least half a cell inside what such a forecast covers."""
        if not resolution > 0:
            raise ValueError(f"resolution must be positive (metres), got {resolution}")
        xmin, ymin, xmax, ymax = bounds
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds must have xmax > xmin and ymax > ymin, got {bounds}")
        x0 = math.ceil(xmin / resolution - 1e-9) * resolution
        y0 = math.ceil(ymin / resolution - 1e-9) * resolution
        nx = int(math.floor((xmax - x0) / resolution + 1e-9))
        ny = int(math.floor((ymax - y0) / resolution + 1e-9))
        if nx < 1 or ny < 1:
            raise ValueError(f"resolution {resolution} m leaves no whole cell inside the bounds "
                             f"{bounds} (at most {min(xmax - xmin, ymax - ymin):g} m)")
        return cls(str(crs).upper(), float(x0), float(y0), float(resolution), float(resolution), nx, ny)

    # --- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx), the shape of a solver array."""
        return (self.ny, self.nx)

    @property
    def spacing(self) -> tuple[float, float]:
        """(dy, dx) in metres, as ``tasks.solve.mttr`` takes it."""
        return (self.dy, self.dx)

    @property
    def x(self) -> np.ndarray:
        """Cell-centre x coordinates (metres), ascending, length nx."""
        return self.x0 + (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y(self) -> np.ndarray:
        """Cell-centre y coordinates (metres), ascending (row index = iy), length ny."""
        return self.y0 + (np.arange(self.ny) + 0.5) * self.dy

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell edges, metres."""
        return (self.x0, self.y0, self.x0 + self.nx * self.dx, self.y0 + self.ny * self.dy)

    @property
    def epsg(self) -> int:
        return int(self.crs.split(":")[1])

    @property
    def transform(self):
        """rasterio ``Affine`` of the **north-up** raster view (row 0 = north)."""
        from affine import Affine

        return Affine(self.dx, 0.0, self.x0, 0.0, -self.dy, self.y0 + self.ny * self.dy)

    def bbox_lonlat(self) -> tuple[float, float, float, float]:
        """(lon_min, lat_min, lon_max, lat_max) in degrees (EPSG:4326) of the grid edges."""
        from pyproj import Transformer

        t = Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)
        xmin, ymin, xmax, ymax = self.bounds
        xs = np.array([xmin, xmax, xmax, xmin, 0.5 * (xmin + xmax), 0.5 * (xmin + xmax)])
        ys = np.array([ymin, ymin, ymax, ymax, ymin, ymax])
        lon, lat = t.transform(xs, ys)
        return (float(np.min(lon)), float(np.min(lat)), float(np.max(lon)), float(np.max(lat)))

    def index_of(self, x: float, y: float) -> tuple[int, int]:
        """(iy, ix) of the cell containing point (x, y) metres; raises if outside."""
        ix = int(math.floor((x - self.x0) / self.dx))
        iy = int(math.floor((y - self.y0) / self.dy))
        if not (0 <= ix < self.nx and 0 <= iy < self.ny):
            raise ValueError(f"point ({x}, {y}) lies outside the grid {self.bounds}")
        return iy, ix

    # --- orientation: the one edge between raster and solver -----------------------------
    def to_raster(self, arr: np.ndarray) -> np.ndarray:
        """Solver array ``[iy, ix]`` (y up) -> north-up raster ``[row, col]``."""
        self._check(arr)
        return np.ascontiguousarray(arr[..., ::-1, :])

    def from_raster(self, arr: np.ndarray) -> np.ndarray:
        """North-up raster ``[row, col]`` -> solver array ``[iy, ix]`` (y up)."""
        self._check(arr)
        return np.ascontiguousarray(arr[..., ::-1, :])

    def _check(self, arr: np.ndarray) -> None:
        if arr.shape[-2:] != self.shape:
            raise ValueError(f"array of shape {arr.shape} does not match grid shape {self.shape}")

    # --- (de)serialisation ------------------------------------------------------------------
    def to_attrs(self) -> dict:
        """Flat attributes for netCDF/JSON (``grid_*`` keys)."""
        return {f"grid_{k}": v for k, v in asdict(self).items()}

    @classmethod
    def from_attrs(cls, attrs: dict) -> "Grid":
        """The grid of a dataset's ``grid_*`` attributes (:func:`hardware.policy_attrs.grid_attrs`,
        the one reader); ``ValueError`` when one is missing."""
        crs, g = grid_attrs(attrs)
        return cls(crs=crs, x0=g.x0, y0=g.y0, dx=g.dx, dy=g.dy, nx=g.nx, ny=g.ny)

    def coords(self) -> dict:
        """xarray coordinates ``x``/``y`` (cell centres, metres, CF attributes)."""
        import xarray as xr

        return {
            "x": xr.DataArray(self.x, dims="x", attrs={"standard_name": "projection_x_coordinate", "units": "m", "axis": "X"}),
            "y": xr.DataArray(self.y, dims="y", attrs={"standard_name": "projection_y_coordinate", "units": "m", "axis": "Y"}),
        }

    def crs_variable(self):
        """A CF ``grid_mapping`` variable (``crs``) with WKT, for netCDF output."""
        import xarray as xr
        from pyproj import CRS

        crs = CRS.from_user_input(self.crs)
        attrs = crs.to_cf()
        attrs["epsg_code"] = self.crs
        return xr.DataArray(np.int32(0), attrs=attrs)
