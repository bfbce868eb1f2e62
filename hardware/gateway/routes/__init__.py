"""The gateway's routes, one module per resource: ``drifter`` (manifest, blob download, log
chunks, status), ``publish`` (blobs and policy sets, operator), ``operator`` (fleet, collect,
audit), ``meta`` (health)."""
