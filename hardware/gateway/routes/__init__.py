"""The gateway's routes, one module per resource: ``drifter`` (manifest, blob download, log
chunks, status), ``publish`` (blobs and policy sets, operator), ``operator`` (fleet, collect,
audit), ``tracks`` and ``regions`` (the fleet page's map data, operator), ``page`` (the
fleet page), ``metadata`` (signed TUF metadata), ``meta`` (health)."""
