"""One process-wide lock for netCDF/HDF5 I/O.

The netCDF-C and HDF5 libraries are not thread-safe, and xarray holds its own locks only around
parts of a write; when dask threads run several stages at once (a policy written while another
is read) the process can crash inside HDF5. Every netCDF read or write in driftnav therefore
happens under ``NETCDF_LOCK``; the I/O is small next to the solves, so serialising it costs little.
"""

import threading

NETCDF_LOCK = threading.RLock()
