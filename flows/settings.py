"""The run's settings from the environment, read once, here, and passed down as values.

Stage code (``tasks/``) reads no environment variable: the CLI and the flows resolve these at
their start (``Settings.from_env()``) and hand the stages plain values (a workspace root, a
catalog root, a gateway target, a key path). One place also means one default for each: the
workspace is ``$DRIFTNAV_HOME``, else ``./driftnav-data``; the catalog ``$DRIFTNAV_CATALOG``,
else ``<workspace>/catalog``.

=============================  ===============================================================
``DRIFTNAV_HOME``              workspace root (``--workspace``)
``DRIFTNAV_CATALOG``           catalog root, a folder or fsspec URL (``--catalog``)
``DRIFTNAV_GATEWAY_URL``       gateway the flows deploy to and collect from (``--gateway``)
``DRIFTNAV_GATEWAY_TOKEN``     operator token (or a file: ``DRIFTNAV_GATEWAY_TOKEN_FILE``)
``DRIFTNAV_SIGNING_KEY``       Ed25519 key that signs policy files (``--key``)
``DRIFTNAV_DASK_ADDRESS``      existing dask scheduler for the solves (``--dask-address``)
``DRIFTNAV_WORKERS``           local solve threads (``--workers``)
``DRIFTNAV_GATEWAY_DB``        the gateway's database (``driftnav gateway|fleet --db``)
=============================  ===============================================================
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from tasks.deploy.target import DeployConfigError, GatewayTarget

DEFAULT_WORKSPACE = "driftnav-data"
ENV = {"home": "DRIFTNAV_HOME", "catalog": "DRIFTNAV_CATALOG", "gateway_url": "DRIFTNAV_GATEWAY_URL",
       "gateway_token": "DRIFTNAV_GATEWAY_TOKEN", "gateway_token_file": "DRIFTNAV_GATEWAY_TOKEN_FILE",
       "signing_key": "DRIFTNAV_SIGNING_KEY", "dask_address": "DRIFTNAV_DASK_ADDRESS",
       "workers": "DRIFTNAV_WORKERS", "gateway_db": "DRIFTNAV_GATEWAY_DB"}


@dataclass(frozen=True)
class Settings:
    """The ``DRIFTNAV_*`` settings (ENV), each None when unset or empty."""

    home: str | None = None
    catalog: str | None = None
    gateway_url: str | None = None
    gateway_token: str | None = None
    gateway_token_file: str | None = None
    signing_key: str | None = None
    dask_address: str | None = None
    workers: int | None = None
    gateway_db: str | None = None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "Settings":
        """Read ENV from ``environ`` (default ``os.environ``); a bad ``DRIFTNAV_WORKERS`` is a
        one-line ValueError naming it."""
        env = os.environ if environ is None else environ
        got = {k: (env.get(v) or None) for k, v in ENV.items()}
        if got["workers"] is not None:
            try:
                got["workers"] = int(got["workers"])
            except ValueError:
                raise ValueError(f"DRIFTNAV_WORKERS must be a whole number of threads, got {got['workers']!r}") from None
        return cls(**got)

    def workspace_root(self, root: str | Path | None = None) -> Path:
        """``root`` (``--workspace``), else ``$DRIFTNAV_HOME``, else ``./driftnav-data``; absolute."""
        return Path(root or self.home or DEFAULT_WORKSPACE).resolve()

    def catalog_root(self, workspace: Path, catalog: str | None = None) -> str:
        """``catalog`` (``--catalog``), else ``$DRIFTNAV_CATALOG``, else ``<workspace>/catalog``."""
        return str(catalog or self.catalog or Path(workspace) / "catalog")

    def gateway(self, url: str | None = None, token_file: str | None = None) -> GatewayTarget | None:
        """The gateway to deploy to and collect from (``url``/``token_file`` from flags first),
        or None when no URL is configured; a URL without a token is a DeployConfigError naming
        the flag and variable."""
        url = url or self.gateway_url
        if not url:
            return None
        token = None if token_file else self.gateway_token
        token_file = token_file or self.gateway_token_file
        if not token and token_file:
            try:
                token = Path(token_file).read_text().strip()
            except OSError as exc:
                raise DeployConfigError(f"operator token file {token_file}: {exc.strerror}; fix --token-file or "
                                        "DRIFTNAV_GATEWAY_TOKEN_FILE") from None
        if not token:
            raise DeployConfigError(f"gateway {url} configured but no operator token: pass --token-file or set "
                                    "DRIFTNAV_GATEWAY_TOKEN_FILE (driftnav fleet add NAME --operator prints one)")
        return GatewayTarget(url.rstrip("/"), token)

    def signing_key_path(self, key: str | None = None) -> Path:
        """``key`` (``--key``), else ``$DRIFTNAV_SIGNING_KEY``: an existing file."""
        key = key or self.signing_key
        if not key:
            raise DeployConfigError("no signing key: pass --key KEY or set DRIFTNAV_SIGNING_KEY "
                                    "(driftnav keys new DIR writes DIR/signing.key)")
        if not Path(key).is_file():
            raise DeployConfigError(f"signing key {key} does not exist (--key / DRIFTNAV_SIGNING_KEY)")
        return Path(key)
