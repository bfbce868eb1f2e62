"""The signed policy file: the artifact a drifter loads (SPEC §4, §6; layout in docs/policy-file.md).

One module owns the format at both ends: :func:`encode` (shore: a policy ``xarray.Dataset`` from
``tasks.solve.policy`` -> bytes) and :func:`decode` (drifter: bytes -> :class:`OnboardPolicy`, or
:class:`PolicyRejected` with a machine-readable ``reason``). The decode path imports only numpy,
zstandard, cryptography and the standard library, because it runs on the drifter's small Linux
computer; ``encode`` reads the Dataset's ``.values``/``.attrs`` and never imports xarray itself.

Layout (all integers little-endian)::

    0   8   magic          b"DNPOLICY"
    8   2   format version uint16 = 1
    10  2   flags          uint16 = 0 (reserved)
    12  8   key id         first 8 bytes of SHA-256(raw Ed25519 public key)
    20  4   header length  uint32 H
    24  H   header         canonical JSON (UTF-8, sorted keys, no spaces)
    24+H 64 signature      Ed25519 over bytes [0, 24+H)  (magic .. header, array hashes included)
    88+H    array blobs    concatenated, lengths and SHA-256 in the header

The signature comes before the arrays so that a truncated file is recognised as truncated (the
signed header says how long the file is) rather than as a bad signature.

Arrays (only what the controller needs): ``v_shore`` and ``v_center`` (seconds) and ``bearing``
(compass degrees) are stored only at the *stored cells* — the water cells, i.e. outside the
policy's avoid set (land) — as uint16 codes ``round(value / step)`` with reserved codes
65534 = +inf and 65535 = NaN; land cells decode to NaN (V) / NaN (bearing). The code sequence
(row-major, ``[iy, ix]``, y up) is delta-coded modulo 2**16 (smooth maps give small steps), its
two bytes split into planes, then compressed with zstandard level 19. ``avoid`` and ``t_shore``
(the two masks that give C = path water, :func:`hardware.regions.path_water`) are bit-packed and
compressed the same way. zstandard rather than zlib: 2-4 % smaller than zlib -9 on these planes
(benchmarks/onboard.py), and above all its frame carries the content size, so decode refuses a
blob that would expand beyond the expected size (no decompression bomb), at the same decode speed.

Optional array ``v_drift`` (seconds, coded as V): the passive drift time to the bank under the
forecast flow and wind push (:func:`tasks.solve.policy.add_drift_time`), used by the ``dwell``
automaton. It is listed in the header and hashed like the others when the policy has it; a file
without it decodes with ``v_drift = None`` (format version unchanged: the header's array list is
self-describing).

Optional header entry ``reach`` (``{"drifter": id, "of_policy_id": hex}``): the file is a policy
cut to one drifter's reach (tasks.deploy.reach), signed for that drifter; its agent refuses a
reach file of another drifter. A reader that does not know it ignores it (format unchanged).

Quantisation steps (documented precision; error <= step / 2): V: 0.05 s, or ``max_finite/65533``
when larger values must fit; bearing: 0.01 degree (codes 0..35999). Policy id: SHA-256 (hex) of
a canonical serialisation of the source policy — the JSON of its attributes (sorted) plus the
float64/uint8 bytes of v_shore, v_center, bearing, t_shore, t_center, avoid (NaN made canonical)
— not of the netCDF bytes, so the id does not depend on the netCDF library's encoding.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import zstandard
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from hardware.geodesy import utm_zone
from hardware.policy_attrs import GridSpec, read_attrs, utc as _utc
from hardware.regions import path_water

MAGIC = b"DNPOLICY"
FORMAT_VERSION = 1
PREFIX = struct.Struct("<8sHH8sI")  # magic, format, flags, key id, header length
SIG_LEN = 64
V_STEP_S = 0.05
BEARING_STEP_DEG = 0.01
CODE_INF = 65534
CODE_NAN = 65535
MAX_CODE = 65533
ZSTD_LEVEL = 19
ARRAYS = ("avoid", "t_shore", "v_shore", "v_center", "bearing")
OPTIONAL_ARRAYS = ("v_drift",)  # written when the policy has it; a reader without it ignores nothing it needs
REASONS = ("truncated", "bad_magic", "unsupported_format", "unknown_key", "bad_signature",
           "hash_mismatch", "expired", "not_yet_valid", "rollback", "wrong_region", "wrong_crs")
CLOCK_SKEW_S = 300.0  # a file "created" up to 5 min in the drifter's future is still accepted


class PolicyRejected(ValueError):
    """A policy file the drifter must not use; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = ""):
        if reason not in REASONS:
            raise ValueError(f"unknown rejection reason {reason!r}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, eq=False)
class OnboardPolicy:
    """A verified, decoded policy file: what the controller uses (SPEC §4, §6).

    Public attributes: ``region_id``, ``path_variant``, ``epsg`` (int) and ``crs``
    ("EPSG:nnnn"), ``grid`` (:class:`GridSpec`), ``tide_phase`` (name), ``tide_time`` and
    ``windows`` (tuple of (from, to) UTC datetimes, half-open; the policy serves a fix whose time
    lies in one of them), ``v_shore_threshold_s`` / ``v_center_threshold_s`` (the 300 s / 8 s of
    §6), ``a_center`` (ā, m/s: the commanded thrust), ``b_center``, ``a_shore`` (m/s),
    ``solver_version``, ``policy_id`` (hex SHA-256 of the source policy), ``policy_version``
    (int, monotonically increasing), ``created``/``expires`` (UTC), ``key_id`` (hex),
    ``v_shore``/``v_center`` (float64 s, inf = not reached, NaN on land), ``bearing`` (float64
    compass degrees clockwise from grid north, NaN where undefined), ``avoid``/``t_shore`` (bool),
    ``path_water`` (C, bool), ``v_step_s``/``bearing_step_deg`` (quantisation steps), ``header``
    (the signed header dict), ``size`` (bytes of the file) and ``v_drift`` (float64 s, the
    passive drift time to the bank; None when the file has none)."""

    region_id: str
    path_variant: str
    epsg: int
    grid: GridSpec
    tide_phase: str
    tide_time: datetime
    windows: tuple
    v_shore_threshold_s: float
    v_center_threshold_s: float
    a_center: float
    b_center: float
    a_shore: float
    solver_version: str
    policy_id: str
    policy_version: int
    created: datetime
    expires: datetime
    key_id: str
    v_shore: np.ndarray
    v_center: np.ndarray
    bearing: np.ndarray
    avoid: np.ndarray
    t_shore: np.ndarray
    path_water: np.ndarray
    v_step_s: float
    bearing_step_deg: float
    header: dict = field(repr=False)
    size: int = 0
    v_drift: np.ndarray | None = field(default=None, repr=False)  # optional (module docstring)

    @property
    def crs(self) -> str:
        return f"EPSG:{self.epsg}"

    def serves(self, t: datetime) -> bool:
        """True when UTC time ``t`` lies in one of the policy's windows [from, to)."""
        return any(a <= t < b for a, b in self.windows)


# --- helpers shared by both ends ----------------------------------------------------------
def _iso(t: datetime) -> str:
    return _utc(t).strftime("%Y-%m-%dT%H:%M:%SZ") if _utc(t).microsecond == 0 else _utc(t).isoformat()


def _canon(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode("ascii")


def public_key_bytes(key) -> bytes:
    """Raw 32 bytes of an Ed25519 public key (object, raw bytes, or PEM bytes/str)."""
    if isinstance(key, Ed25519PrivateKey):
        key = key.public_key()
    if isinstance(key, str):
        key = key.encode()
    if isinstance(key, (bytes, bytearray)):
        if len(key) == 32:
            return bytes(key)
        key = serialization.load_pem_public_key(bytes(key))
    if not isinstance(key, Ed25519PublicKey):
        raise ValueError(f"not an Ed25519 public key: {type(key).__name__}")
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def key_id(key) -> str:
    """Key id (16 hex chars): the first 8 bytes of SHA-256 of the raw public key."""
    return hashlib.sha256(public_key_bytes(key)).digest()[:8].hex()


def generate_keypair(directory) -> tuple[Path, Path]:
    """Write a new Ed25519 key pair: ``DIR/signing.key`` (PKCS#8 PEM, mode 0600, refuses to
    overwrite) and ``DIR/signing.pub`` (SubjectPublicKeyInfo PEM). Returns both paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    priv_path, pub_path = d / "signing.key", d / "signing.pub"
    for p in (priv_path, pub_path):
        if p.exists():
            raise FileExistsError(f"{p} exists; refusing to overwrite a key (choose another DIR)")
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(priv_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
        f.flush()
        os.fsync(f.fileno())
    os.chmod(priv_path, 0o600)
    pub_pem = key.public_key().public_bytes(serialization.Encoding.PEM,
                                            serialization.PublicFormat.SubjectPublicKeyInfo)
    tmp = pub_path.with_suffix(".pub.tmp")
    tmp.write_bytes(pub_pem)
    os.replace(tmp, pub_path)
    return priv_path, pub_path


def load_signing_key(path):
    """The Ed25519 private key in a PEM file (as written by :func:`generate_keypair`)."""
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path} is not an unencrypted PEM private key ({exc}); "
                         f"make one with `driftnav keys new DIR`") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"{path} holds a {type(key).__name__}, not an Ed25519 key")
    return key


def load_public_key(path):
    """The Ed25519 public key in a PEM file (``signing.pub``)."""
    try:
        return serialization.load_pem_public_key(Path(path).read_bytes())
    except ValueError as exc:
        raise ValueError(f"{path} is not a PEM public key ({exc})") from None


# --- quantisation and array coding ----------------------------------------------------------
def _v_step(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    top = float(finite.max()) if finite.size else 0.0
    if top < 0:
        raise ValueError("time maps must be >= 0 seconds")
    return max(V_STEP_S, top / MAX_CODE)


def _codes(values: np.ndarray, step: float) -> np.ndarray:
    out = np.full(values.shape, CODE_NAN, dtype=np.uint16)
    fin = np.isfinite(values)
    q = np.rint(values[fin] / step)
    if q.size and (q.min() < 0 or q.max() > MAX_CODE):
        raise ValueError(f"values outside the codable range [0, {MAX_CODE * step}]")
    out[fin] = q.astype(np.uint16)
    out[np.isposinf(values)] = CODE_INF
    return out


def _uncode(codes: np.ndarray, step: float) -> np.ndarray:
    out = codes.astype(np.float64) * step
    out[codes == CODE_INF] = np.inf
    out[codes == CODE_NAN] = np.nan
    return out


def _pack16(codes: np.ndarray) -> bytes:
    """uint16 sequence -> delta mod 2**16 -> low/high byte planes (compressed later)."""
    c = codes.astype(np.uint16)
    d = np.empty_like(c)
    if c.size:
        d[0] = c[0]
        d[1:] = c[1:] - c[:-1]  # wraps modulo 2**16
    b = d.astype("<u2").view(np.uint8).reshape(-1, 2)
    return b[:, 0].tobytes() + b[:, 1].tobytes()


def _unpack16(raw: bytes, n: int) -> np.ndarray:
    if len(raw) != 2 * n:
        raise ValueError("plane length mismatch")
    planes = np.frombuffer(raw, dtype=np.uint8)
    b = np.empty((n, 2), dtype=np.uint8)
    b[:, 0] = planes[:n]
    b[:, 1] = planes[n:]
    d = b.reshape(-1).view("<u2")
    return np.cumsum(d, dtype=np.uint16)


def _compress(raw: bytes) -> bytes:
    return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True,
                                    write_checksum=False).compress(raw)


def _decompress(blob: bytes, expected: int) -> bytes:
    size = zstandard.get_frame_parameters(blob).content_size
    if size != expected:  # checked before any allocation: no decompression bomb
        raise ValueError(f"compressed frame declares {size} bytes, expected {expected}")
    return zstandard.ZstdDecompressor().decompress(blob, max_output_size=expected)


# --- policy id ------------------------------------------------------------------------------
def _jsonable(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v if isinstance(v, (str, int, float, bool)) or v is None else str(v)


def policy_id(policy) -> str:
    """Hex SHA-256 of the source policy's content: canonical JSON of its attributes, then the
    C-order bytes of each policy array (float64 for v_shore/v_center/bearing with one NaN bit
    pattern, uint8 for the masks), each preceded by its name and shape; ``v_drift`` last, only
    when present (a policy without it keeps the id it always had)."""
    h = hashlib.sha256()
    h.update(_canon({k: _jsonable(v) for k, v in sorted(policy.attrs.items())}))
    names = ("v_shore", "v_center", "bearing", "t_shore", "t_center", "avoid") + tuple(
        n for n in OPTIONAL_ARRAYS if n in policy.data_vars)
    for name in names:
        a = np.asarray(policy[name].values)
        a = np.ascontiguousarray(a, dtype=np.uint8 if name in ("t_shore", "t_center", "avoid") else np.float64)
        if a.dtype == np.float64:
            a = np.where(np.isnan(a), np.nan, a)  # one NaN bit pattern
        h.update(_canon({"name": name, "shape": list(a.shape)}))
        h.update(a.astype(a.dtype.newbyteorder("<")).tobytes())
    return h.hexdigest()


# --- shore end --------------------------------------------------------------------------------
def encode(policy, *, signing_key, policy_version: int, expires: datetime,
           created: datetime | None = None) -> bytes:
    """Pack a policy Dataset (``tasks.solve.policy`` layout) into signed policy-file bytes.

    ``signing_key``: an Ed25519 private key (``cryptography``) or a path to its PEM file;
    ``policy_version``: a non-negative int, larger than every earlier version of the same policy
    slot (drifters refuse older ones: rollback); ``expires``/``created``: UTC datetimes (created
    defaults to now, whole seconds). Ed25519 is deterministic, so the same inputs (created
    included) give the same bytes."""
    if not isinstance(signing_key, Ed25519PrivateKey):
        signing_key = load_signing_key(signing_key)
    if isinstance(policy_version, bool) or not isinstance(policy_version, (int, np.integer)) or policy_version < 0:
        raise ValueError(f"policy_version must be a non-negative integer, got {policy_version!r}")
    created = _utc(created) if created is not None else datetime.now(timezone.utc).replace(microsecond=0)
    expires = _utc(expires)
    if not expires > created:
        raise ValueError(f"expires ({_iso(expires)}) must be after created ({_iso(created)})")
    pa = read_attrs(policy.attrs)
    ny, nx = pa.grid.ny, pa.grid.nx
    avoid = np.asarray(policy["avoid"].values).astype(bool)
    t_shore = np.asarray(policy["t_shore"].values).astype(bool)
    stored = ~avoid
    blobs, meta = [], []
    for name in ARRAYS + tuple(n for n in OPTIONAL_ARRAYS if n in policy.data_vars):
        if name in ("avoid", "t_shore"):
            m = avoid if name == "avoid" else t_shore
            if m.shape != (ny, nx):
                raise ValueError(f"{name} has shape {m.shape}, expected {(ny, nx)}")
            raw = np.packbits(m.reshape(-1)).tobytes()
            entry = {"name": name, "coding": "bits", "cells": "all", "count": int(m.size)}
        else:
            a = np.asarray(policy[name].values, dtype=np.float64)
            if a.shape != (ny, nx):
                raise ValueError(f"{name} has shape {a.shape}, expected {(ny, nx)}")
            vals = a[stored]
            if name == "bearing":
                step = BEARING_STEP_DEG
                vals = np.where(np.isfinite(vals), np.mod(vals, 360.0), np.nan)
                codes = _codes(vals, step)
                codes[codes == round(360.0 / step)] = 0  # 360° is 0°
            else:
                step = _v_step(vals)
                codes = _codes(vals, step)
            raw = _pack16(codes)
            entry = {"name": name, "coding": "u16-delta-planes", "cells": "water", "count": int(vals.size),
                     "step": step, "code_inf": CODE_INF, "code_nan": CODE_NAN}
        blob = _compress(raw)
        entry.update({"compression": "zstd", "raw_length": len(raw), "length": len(blob),
                      "sha256": hashlib.sha256(blob).hexdigest()})
        blobs.append(blob)
        meta.append(entry)
    header = {
        "region_id": pa.region_id,
        "path_variant": pa.variant,
        "epsg": pa.epsg,
        "grid": {"x0": pa.grid.x0, "y0": pa.grid.y0, "dx": pa.grid.dx, "dy": pa.grid.dy, "nx": nx, "ny": ny},
        "tide_phase": pa.phase,
        "tide_time": _iso(pa.tide_time),
        "windows": [[_iso(w0), _iso(w1)] for w0, w1 in pa.windows],
        "thresholds": {"v_shore_threshold_s": pa.v_shore_threshold_s, "v_center_threshold_s": pa.v_center_threshold_s},
        "a_center": pa.a_center, "b_center": pa.b_center,
        "a_shore": pa.a_shore,
        "solver_version": pa.solver_version,
        "policy_id": policy_id(policy),
        "policy_version": int(policy_version),
        "created": _iso(created),
        "expires": _iso(expires),
        "key_id": key_id(signing_key),
        "arrays": meta,
        "file_length": 0,
    }
    if policy.attrs.get("reach_drifter"):  # a reach file (module docstring): whose, cut from which policy
        header["reach"] = {"drifter": str(policy.attrs["reach_drifter"]),
                           "of_policy_id": str(policy.attrs.get("reach_of_policy_id", ""))}
    body = sum(len(b) for b in blobs)
    # the file length depends on the header length, which depends on the digits of the length
    for _ in range(3):
        hb = _canon(header)
        header["file_length"] = PREFIX.size + len(hb) + SIG_LEN + body
    hb = _canon(header)
    assert PREFIX.size + len(hb) + SIG_LEN + body == header["file_length"]
    signed = PREFIX.pack(MAGIC, FORMAT_VERSION, 0, bytes.fromhex(header["key_id"]), len(hb)) + hb
    return signed + signing_key.sign(signed) + b"".join(blobs)


# --- drifter end ----------------------------------------------------------------------------
def _trusted(trusted_keys) -> dict:
    if isinstance(trusted_keys, dict):
        items = list(trusted_keys.values())
    elif isinstance(trusted_keys, (bytes, str)) or not hasattr(trusted_keys, "__iter__"):
        items = [trusted_keys]
    else:
        items = list(trusted_keys)
    out = {}
    for k in items:
        raw = public_key_bytes(k)
        out[hashlib.sha256(raw).digest()[:8]] = Ed25519PublicKey.from_public_bytes(raw)
    return out


def read_header(data: bytes) -> dict:
    """The header JSON of a policy file WITHOUT verifying it (for display and routing only)."""
    if len(data) < PREFIX.size:
        raise PolicyRejected("truncated", f"{len(data)} bytes, the fixed prefix alone is {PREFIX.size}")
    magic, fmt, _flags, _kid, hlen = PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise PolicyRejected("bad_magic", f"starts with {magic!r}, expected {MAGIC!r}")
    if fmt != FORMAT_VERSION:
        raise PolicyRejected("unsupported_format", f"format version {fmt}, this reader knows {FORMAT_VERSION}")
    if len(data) < PREFIX.size + hlen + SIG_LEN:
        raise PolicyRejected("truncated", f"{len(data)} bytes, header and signature need {PREFIX.size + hlen + SIG_LEN}")
    try:
        return json.loads(data[PREFIX.size:PREFIX.size + hlen].decode("ascii"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise PolicyRejected("unsupported_format", f"header is not JSON: {exc}") from None


def decode(data: bytes, *, trusted_keys, region_id: str | None = None, crs: str | int | None = None,
           min_version: int = 0, now: datetime | None = None) -> OnboardPolicy:
    """Verify and unpack policy-file bytes; raise :class:`PolicyRejected` on any doubt.

    Order of checks: length, magic, format, key id in ``trusted_keys`` (Ed25519 public keys:
    objects, raw 32 bytes or PEM, as a list or a dict), signature over magic..header, file
    length, each array's SHA-256 (before decompressing), then region (``region_id``), CRS
    (``crs``: "EPSG:n" or n), version >= ``min_version`` (rollback), ``now`` (UTC, default the
    system clock) before ``expires`` and not before ``created`` − 5 min."""
    data = bytes(data)
    header_probe = len(data) >= PREFIX.size
    if not header_probe:
        raise PolicyRejected("truncated", f"{len(data)} bytes, the fixed prefix alone is {PREFIX.size}")
    magic, fmt, _flags, kid, hlen = PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise PolicyRejected("bad_magic", f"starts with {magic!r}, expected {MAGIC!r}")
    if fmt != FORMAT_VERSION:
        raise PolicyRejected("unsupported_format", f"format version {fmt}, this reader knows {FORMAT_VERSION}")
    keys = _trusted(trusted_keys)
    if kid not in keys:
        raise PolicyRejected("unknown_key", f"signed by key {kid.hex()}, trusted: {sorted(k.hex() for k in keys)}")
    end = PREFIX.size + hlen
    if len(data) < end + SIG_LEN:
        raise PolicyRejected("truncated", f"{len(data)} bytes, header and signature need {end + SIG_LEN}")
    try:
        keys[kid].verify(data[end:end + SIG_LEN], data[:end])
    except InvalidSignature:
        raise PolicyRejected("bad_signature", f"Ed25519 signature does not match key {kid.hex()}") from None
    try:
        h = json.loads(data[PREFIX.size:end].decode("ascii"))
        arrays = {a["name"]: a for a in h["arrays"]}
        g = h["grid"]
        grid = GridSpec(float(g["x0"]), float(g["y0"]), float(g["dx"]), float(g["dy"]), int(g["nx"]), int(g["ny"]))
        windows = tuple((_utc(a), _utc(b)) for a, b in h["windows"])
        created, expires = _utc(h["created"]), _utc(h["expires"])
        total = int(h["file_length"])
        th = h["thresholds"]
        fields = dict(region_id=str(h["region_id"]), path_variant=str(h["path_variant"]), epsg=int(h["epsg"]),
                      tide_phase=str(h["tide_phase"]), tide_time=_utc(h["tide_time"]),
                      v_shore_threshold_s=float(th["v_shore_threshold_s"]),
                      v_center_threshold_s=float(th["v_center_threshold_s"]), a_center=float(h["a_center"]),
                      b_center=float(h["b_center"]), a_shore=float(h["a_shore"]),
                      solver_version=str(h["solver_version"]), policy_id=str(h["policy_id"]),
                      policy_version=int(h["policy_version"]))
        steps = {n: float(arrays[n]["step"]) for n in ("v_shore", "v_center", "bearing")}
        lengths = [int(e["length"]) for e in h["arrays"]]
        hashes = [(str(e["name"]), str(e["sha256"])) for e in h["arrays"]]
        missing = [n for n in ARRAYS if n not in arrays]
    except (KeyError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise PolicyRejected("unsupported_format", f"signed header not understood: {exc!r}") from None
    if missing:
        raise PolicyRejected("unsupported_format", f"header lists no array(s) {missing}")
    if len(data) != total:
        raise PolicyRejected("truncated", f"{len(data)} bytes, the signed header says {total}")
    off = end + SIG_LEN
    decoded = {}
    for entry, n, (name, digest) in zip(h["arrays"], lengths, hashes):
        blob = data[off:off + n]
        off += n
        if hashlib.sha256(blob).hexdigest() != digest:
            raise PolicyRejected("hash_mismatch", f"array {name} does not match its SHA-256")
        decoded[name] = (entry, blob)
    if region_id is not None and fields["region_id"] != region_id:
        raise PolicyRejected("wrong_region", f"policy for region {fields['region_id']!r}, this drifter is in {region_id!r}")
    if crs is not None:
        want = int(str(crs).upper().replace("EPSG:", ""))
        if fields["epsg"] != want:
            raise PolicyRejected("wrong_crs", f"policy in EPSG:{fields['epsg']}, expected EPSG:{want}")
    try:
        utm_zone(fields["epsg"])            # the drifter projects its fixes with UTM only
    except ValueError as exc:
        raise PolicyRejected("wrong_crs", str(exc)) from None
    if fields["policy_version"] < int(min_version):
        raise PolicyRejected("rollback", f"version {fields['policy_version']} is older than {min_version} already seen")
    now = _utc(now) if now is not None else datetime.now(timezone.utc)
    if now >= expires:
        raise PolicyRejected("expired", f"expired {_iso(expires)}, now {_iso(now)}")
    if (created - now).total_seconds() > CLOCK_SKEW_S:
        raise PolicyRejected("not_yet_valid", f"created {_iso(created)} is after now {_iso(now)}")
    ny, nx = grid.shape
    try:
        avoid = _bits(decoded["avoid"], ny * nx).reshape(ny, nx)
        t_shore = _bits(decoded["t_shore"], ny * nx).reshape(ny, nx)
        stored = ~avoid
        maps = {}
        for name in ("v_shore", "v_center", "bearing") + tuple(n for n in OPTIONAL_ARRAYS if n in decoded):
            entry, blob = decoded[name]
            n = int(entry["count"])
            if n != int(stored.sum()):
                raise ValueError(f"{name}: {n} values for {int(stored.sum())} water cells")
            codes = _unpack16(_decompress(blob, 2 * n), n)
            full = np.full((ny, nx), np.nan)
            full[stored] = _uncode(codes, float(entry["step"]))
            maps[name] = full
    except Exception as exc:  # signed and hashed but not decodable: a writer this reader does not know
        raise PolicyRejected("unsupported_format", f"arrays not decodable: {exc}") from None

    return OnboardPolicy(
        **fields, grid=grid, windows=windows, created=created, expires=expires, key_id=kid.hex(),
        v_shore=maps["v_shore"], v_center=maps["v_center"], bearing=maps["bearing"], avoid=avoid, t_shore=t_shore,
        path_water=path_water(t_shore, avoid), v_step_s=max(steps["v_shore"], steps["v_center"]),
        bearing_step_deg=steps["bearing"],
        header=h, size=len(data), v_drift=maps.get("v_drift"))


def _bits(item, n: int) -> np.ndarray:
    _entry, blob = item
    raw = _decompress(blob, (n + 7) // 8)
    return np.unpackbits(np.frombuffer(raw, dtype=np.uint8), count=n).astype(bool)
