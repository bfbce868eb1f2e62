"""The drifter protocol from the client's side: the gateway's URL paths (the routes are declared
with these same templates) and one typed client over httpx, used by the drifter's agent, by
deploy (publish) and by collect. Nothing else in the project spells a gateway path or builds a
gateway request body by hand.

Depends on httpx and pydantic only (``hardware.gateway.schemas``): the drifter imports it.

Errors: :class:`GatewayBusy` for 429 and 5xx (retry later, ``retry_after`` seconds if the
gateway said), :class:`GatewayError` for any other refusal (``status`` is the HTTP code); a
dropped link raises httpx's ``TransportError`` as is.
"""

from __future__ import annotations

import contextlib
import hashlib
from typing import Iterator

import httpx

from hardware.gateway.schemas import (BlobOut, ChunkInfo, ChunkReceipt, CollectedIn, CollectedOut, FleetRow,
                                      Manifest, PolicySetIn, PolicySetOut, QuarantineReceipt, QuarantineRecordIn,
                                      QuarantineRecordOut, StatusIn)

# ---- the protocol's paths (FastAPI templates; the routes use them as they are) ----

HEALTH = "/healthz"
BLOB = "/v1/blobs/{sha256}"
POLICY_SETS = "/v1/policy-sets"
MANIFEST = "/v1/drifters/{drifter}/manifest"
CHUNK = "/v1/drifters/{drifter}/chunks/{boot}/{first_seq}/{last_seq}"
STATUS = "/v1/drifters/{drifter}/status"
QUARANTINE = "/v1/drifters/{drifter}/quarantine/{key}"
QUARANTINE_LIST = "/v1/quarantine"
FLEET = "/v1/fleet"
FLEET_TRACKS = "/v1/fleet/tracks"    # the drifters' tracks from the accepted fixes of their chunks
FLEET_REGIONS = "/v1/fleet/regions"  # water / danger / lanes of the signed set's policy files serving now
FLEET_PAGE = "/fleet"                # the live fleet page (static HTML+JS; its data come from the two above)
CHUNKS = "/v1/chunks"
CHUNK_ACCEPTED = "/v1/chunks/{chunk_id}/accepted"
CHUNK_QUARANTINE = "/v1/chunks/{chunk_id}/quarantine"
CHUNKS_COLLECTED = "/v1/chunks/collected"
AUDIT = "/v1/audit"
METADATA = "/v1/metadata/{name}"  # the fleet's TUF metadata: N.root.json, timestamp/snapshot/targets.json

OCTETS = {"Content-Type": "application/octet-stream"}


def quarantine_key(log: str, start: int, end: int, kind: str) -> str:
    """The key of a quarantine record: a hash of the log file name, the byte range it covers and
    its kind ("lines" or "refused"); byte ranges of an append-only log never overlap, so two
    different records never share a key."""
    return hashlib.sha256(f"{log}:{start}:{end}:{kind}".encode()).hexdigest()


class GatewayError(RuntimeError):
    """The gateway refused a request in a way a retry will not fix (auth, conflict, limits)."""

    def __init__(self, msg: str, status: int = 0):
        super().__init__(msg)
        self.status = status


class GatewayBusy(RuntimeError):
    """429 or 5xx: try again later (``retry_after`` seconds if the gateway said)."""

    def __init__(self, msg: str, retry_after: float | None = None, status: int = 0):
        super().__init__(msg)
        self.retry_after = retry_after
        self.status = status


def check(r: httpx.Response, what: str = "") -> None:
    """Raise :class:`GatewayBusy` / :class:`GatewayError` for a refusal (reads a streamed body)."""
    if r.status_code < 400:
        return
    r.read()
    doing = what or f"{r.request.method} {r.request.url.path}"
    if r.status_code == 429 or r.status_code >= 500:
        ra = r.headers.get("retry-after")
        raise GatewayBusy(f"gateway answered {r.status_code} to {doing}",
                          float(ra) if ra and ra.isdigit() else None, r.status_code)
    raise GatewayError(f"gateway refused {doing}: {r.status_code} {r.text[:300]}", r.status_code)


class GatewayClient:
    """One identity's session with the gateway at ``base_url`` (bearer ``token``).
    ``transport``: an httpx transport (a simulated link, a test double); ``verify``: what httpx
    verifies the server's certificate with (an ``ssl.SSLContext``, a CA file path, or True)."""

    def __init__(self, base_url: str, token: str, *, transport: httpx.BaseTransport | None = None,
                 timeout: float = 30.0, verify=True):
        self.http = httpx.Client(base_url=base_url.rstrip("/"), transport=transport, timeout=timeout, verify=verify,
                                 headers={"Authorization": f"Bearer {token}"})

    def close(self) -> None:
        self.http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _call(self, method: str, path: str, what: str = "", **kw) -> httpx.Response:
        r = self.http.request(method, path, **kw)
        check(r, what)
        return r

    # ---- the drifter's calls ----

    def manifest(self, drifter: str) -> Manifest:
        """What ``drifter`` must hold now and next (unsigned: only says what to fetch)."""
        return Manifest.model_validate_json(self._call("GET", MANIFEST.format(drifter=drifter)).content)

    @contextlib.contextmanager
    def blob_stream(self, sha256: str, start: int = 0) -> Iterator[httpx.Response]:
        """The policy file at ``sha256`` as a streamed response, from byte ``start`` (a Range
        request when > 0; the caller checks for 206)."""
        headers = {"Range": f"bytes={start}-"} if start else {}
        with self.http.stream("GET", BLOB.format(sha256=sha256), headers=headers) as r:
            check(r)
            yield r

    def put_chunk(self, drifter: str, boot: str, first_seq: int, last_seq: int, body: bytes) -> ChunkReceipt:
        """Upload log lines ``first_seq..last_seq`` of ``boot`` (idempotent per key)."""
        r = self._call("PUT", CHUNK.format(drifter=drifter, boot=boot, first_seq=first_seq, last_seq=last_seq),
                       content=body, headers=OCTETS)
        return ChunkReceipt.model_validate_json(r.content)

    def post_status(self, drifter: str, status: StatusIn) -> None:
        self._call("POST", STATUS.format(drifter=drifter), json=status.model_dump(mode="json", exclude_none=True))

    def put_quarantine(self, drifter: str, record: QuarantineRecordIn, kind: str = "lines") -> QuarantineReceipt:
        """Report log lines no chunk carries; keyed by the log bytes they came from
        (:func:`quarantine_key`), so a repeat is stored once."""
        key = quarantine_key(record.log, record.start, record.end, kind)
        r = self._call("PUT", QUARANTINE.format(drifter=drifter, key=key), json=record.model_dump(mode="json"))
        return QuarantineReceipt.model_validate_json(r.content)

    # ---- the operator's calls ----

    def put_blob(self, data: bytes, what: str = "") -> BlobOut:
        sha = hashlib.sha256(data).hexdigest()
        r = self._call("PUT", BLOB.format(sha256=sha), what or f"the upload of blob {sha[:12]}", content=data,
                       headers=OCTETS)
        return BlobOut.model_validate_json(r.content)

    def publish(self, body: PolicySetIn) -> PolicySetOut:
        r = self._call("POST", POLICY_SETS, "the publish", json=body.model_dump(mode="json"))
        return PolicySetOut.model_validate_json(r.content)

    def chunks(self, *, collected: bool | None = None, after_id: int = 0, limit: int = 100) -> list[ChunkInfo]:
        params = {"after_id": after_id, "limit": limit}
        if collected is not None:
            params["collected"] = "true" if collected else "false"
        r = self._call("GET", CHUNKS, "the chunk list", params=params)
        return [ChunkInfo.model_validate(x) for x in r.json()]

    def all_chunks(self, page: int = 1000) -> list[ChunkInfo]:
        """Every chunk the gateway holds, page by page."""
        out: list[ChunkInfo] = []
        while True:
            more = self.chunks(after_id=out[-1].chunk_id if out else 0, limit=page)
            out += more
            if len(more) < page:
                return out

    def chunk_accepted(self, chunk_id: int) -> bytes:
        """The accepted lines of a chunk, checked against the gateway's ETag (their SHA-256)."""
        r = self._call("GET", CHUNK_ACCEPTED.format(chunk_id=chunk_id), f"chunk {chunk_id}")
        etag = r.headers.get("etag", "").strip('"')
        if etag and etag != hashlib.sha256(r.content).hexdigest():
            raise GatewayError(f"chunk {chunk_id}: body does not match its ETag (link corrupted it); rerun collect")
        return r.content

    def mark_collected(self, ids: list[int]) -> CollectedOut:
        r = self._call("POST", CHUNKS_COLLECTED, "marking chunks collected",
                       json=CollectedIn(ids=list(ids)).model_dump(mode="json"))
        return CollectedOut.model_validate_json(r.content)

    def quarantine(self, drifter: str | None = None, after_id: int = 0, limit: int = 100) -> list[QuarantineRecordOut]:
        params = {"after_id": after_id, "limit": limit, **({"drifter": drifter} if drifter else {})}
        r = self._call("GET", QUARANTINE_LIST, "the quarantine list", params=params)
        return [QuarantineRecordOut.model_validate(x) for x in r.json()]

    def metadata_base_url(self) -> str:
        """Where ``tuf.ngclient`` finds the metadata (``<base>/v1/metadata/``)."""
        return str(self.http.base_url).rstrip("/") + METADATA.format(name="")

    def put_metadata(self, name: str, data: bytes) -> None:
        """Upload one signed metadata file (operator)."""
        self._call("PUT", METADATA.format(name=name), f"the upload of {name}", content=data,
                   headers={"Content-Type": "application/json"})

    def fleet(self) -> list[FleetRow]:
        return [FleetRow.model_validate(x) for x in self._call("GET", FLEET, "the fleet list").json()]
