"""Deploy: pack the day's policies into signed policy files and publish them, with a mission's
assignment of drifters to path variants, on the gateway.

Plain functions over paths and small dicts (the flows' ``deploy`` stage wraps :func:`deploy`).
Configuration (the gateway URL, the operator token, the Ed25519 signing key) is resolved by the
CLI and the flows (``flows.settings.Settings``) and handed in as values: this module reads no
environment variable.

Versions: a file's ``policy_version`` is the TUF repository's targets version of its
publication (``tasks.deploy.tuf_repo``: a counter kept by the signing side), so every later
publication, a same-day correction included, is newer; without a repository (the simulator)
``YYYYMMDD * 10000 + minute of the UTC day`` (:func:`policy_version`).
Times: UTC; the set is valid from the earliest to the latest tide-phase window of the day and
every file expires ``EXPIRY_MARGIN`` after the set's end.
"""

from __future__ import annotations

import logging
from dataclasses import asdict
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx

from hardware.gateway.client import GatewayClient
from hardware.gateway.schemas import FileIn, PolicySetIn
from hardware.policy_file import encode, load_signing_key
from tasks.deploy import tuf_repo
from tasks.deploy.packed import PackedFile, write_packed
from tasks.deploy.reach import is_tiled_policy, pack_reaches, source_attrs
from tasks.deploy.target import GatewayTarget
from tasks.solve.policy import read_policy

EXPIRY_MARGIN = timedelta(hours=12)
log = logging.getLogger("driftnav.deploy")


def policy_version(date: str, published: datetime) -> int:
    """``YYYYMMDD * 10000 + minute of the UTC day of publication`` (see the module docstring)."""
    day = datetime.strptime(date, "%Y-%m-%d")
    p = published.astimezone(timezone.utc)
    return int(day.strftime("%Y%m%d")) * 10000 + p.hour * 60 + p.minute


def pack_policies(policy_paths, *, signing_key, version: int, out_dir, created: datetime | None = None,
                  expires: datetime | None = None) -> list[PackedFile]:
    """Sign every policy netCDF of ``policy_paths`` into ``out_dir/<variant>-<phase>.dnp``
    (atomic). ``expires`` defaults to the latest window end of all files + ``EXPIRY_MARGIN``."""
    datasets = [read_policy(p) for p in policy_paths]
    if not datasets:
        raise ValueError("deploy: no policy files to pack (run `driftnav daily --date D` first)")
    if expires is None:
        ends = [datetime.fromisoformat(str(ds.attrs["valid_to"]).replace("Z", "+00:00")) for ds in datasets]
        expires = max(ends) + EXPIRY_MARGIN
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [write_packed(encode(ds, signing_key=signing_key, policy_version=version, expires=expires,
                                created=created), out_dir) for ds in datasets]


def publish_set(target: GatewayTarget, packed: list[PackedFile], *, name: str, assignment: dict | None = None,
                default_variant: str | None = None, mission: str | None = None,
                transport: httpx.BaseTransport | None = None) -> dict:
    """Upload each file (content-addressed, so a repeat is a no-op) and publish the set.
    Returns the gateway's record of the set (id, window, counts)."""
    body = PolicySetIn(name=name, mission=mission, valid_from=min(f.valid_from for f in packed),
                       valid_to=max(f.valid_to for f in packed), assignment=dict(assignment or {}),
                       default_variant=default_variant,
                       files=[FileIn(**{k: v for k, v in asdict(f).items() if k != "path"}) for f in packed])
    with GatewayClient(target.url, target.token, transport=transport, timeout=60) as c:
        for f in packed:
            c.put_blob(Path(f.path).read_bytes(), what=f"the upload of {f.variant}/{f.phase}")
        return c.publish(body).model_dump(mode="json")


def deploy(policy_paths, *, date: str, out_dir, target: GatewayTarget, signing_key, mission: str | None = None,
           assignment: dict | None = None, published: datetime | None = None,
           transport: httpx.BaseTransport | None = None, repo=None, reaches: dict | None = None) -> dict:
    """Pack ``policy_paths`` (one day's policies) and publish them; ``assignment`` (drifter ->
    variant, from the mission) or, without one, every drifter gets the day's first variant
    (alphabetical) as the default. Returns {set, files, reach_files, sources, version,
    default_variant, tuf} (``sources``: [variant, phase] of each of ``policy_paths``, in order).

    ``reaches`` (the mission's, ``{drifter: {"route": [[x, y], ...] (m), "half_width_m": m}}``,
    each drifter one ``assignment`` names): each such drifter also gets its variant's policies
    cut to its reach (tasks.deploy.reach.pack_reaches, into ``out_dir/<drifter>/``), signed the
    same way and published in the same set as files for that drifter only (``drifter`` in the
    gateway's record and in the TUF targets' ``custom``); the whole files stay in the set for
    the drifters without a reach. ``reach_files``: those files, in ``files``' form.
    ``policy_paths`` may name tiled policies' folders (``policy.json``, a network's policy): they
    are sent as reach files only, so every drifter of their variants needs a reach.

    With a TUF repository (``repo``; by default ``<folder of the signing key>/tuf`` when
    ``signing_key`` is a path, created on the first deploy) the version is the repository's
    next targets version (a counter: a same-day correction is newer), and the signed metadata
    (targets listing every file, snapshot, timestamp) is uploaded after the set. Without one
    (a key object and no ``repo``: the simulator) the version comes from the clock
    (:func:`policy_version`) and drifters rely on the policy files' own signatures only."""
    published = published or datetime.now(timezone.utc)
    key = signing_key
    if repo is None and isinstance(signing_key, (str, Path)):
        repo = Path(signing_key).parent / "tuf"
    if isinstance(signing_key, (str, Path)):
        key = load_signing_key(signing_key)
    if repo is not None and not (Path(repo) / "root.json").exists():
        root = tuf_repo.init_repo(repo, key)
        log.warning("new TUF repository %s: enrol every drifter with %s (STATE/trusted/root.json) and move "
                    "%s offline", repo, root, Path(repo) / tuf_repo.ROOT_KEY)
    version = tuf_repo.next_version(repo) if repo is not None else policy_version(date, published)
    if reaches and not assignment:
        raise ValueError("reaches: a reach is for a drifter the mission's assignment names; this deploy has none")
    policy_paths = list(policy_paths)
    if not policy_paths:
        raise ValueError("deploy: no policy files to pack (run `driftnav daily --date D` first)")
    attrs = [source_attrs(p) for p in policy_paths]
    sources = [[str(a["path_variant"]), str(a["tide_phase"])] for a in attrs]
    variants = sorted({v for v, _ in sources})
    missing = sorted(set((assignment or {}).values()) - set(variants))
    if missing:
        raise ValueError(f"mission {mission!r} assigns variant(s) {missing} but the day's policies have {variants}")
    tiled = sorted({v for p, (v, _) in zip(policy_paths, sources) if is_tiled_policy(p)})
    if tiled:  # a network's tiled policy is sent as reach files only (a whole file would be the network)
        if not assignment:
            raise ValueError(f"variant(s) {tiled} are tiled policies, sent as reach files only: give the mission "
                             f"an assignment and reaches")
        bare = sorted(d for d, v in assignment.items() if v in tiled and d not in (reaches or {}))
        if bare:
            raise ValueError(f"reaches.{bare[0]}: drifter {bare[0]} takes the tiled variant {assignment[bare[0]]!r}, "
                             f"which is sent as reach files only; give it a reach ({len(bare)} drifter(s) lack one)")
    created = published.replace(microsecond=0)
    expires = max(datetime.fromisoformat(str(a["valid_to"]).replace("Z", "+00:00")) for a in attrs) + EXPIRY_MARGIN
    whole = [p for p in policy_paths if not is_tiled_policy(p)]
    packed = pack_policies(whole, signing_key=key, version=version, out_dir=out_dir, created=created,
                           expires=expires) if whole else []
    cut = []
    if reaches:
        by_drifter = pack_reaches(policy_paths, reaches, assignment, signing_key=key, version=version,
                                  out_dir=out_dir, expires=expires, created=created)
        cut = [f for d in sorted(by_drifter) for f in by_drifter[d]]
    default = None if assignment else variants[0]
    name = f"{date}" + (f"-{mission}" if mission else "")
    rec = publish_set(target, packed + cut, name=name, assignment=assignment, default_variant=default,
                      mission=mission, transport=transport)
    tuf = None
    if repo is not None:
        tuf_repo.publish(repo, key, [asdict(f) for f in packed + cut], assignment=dict(assignment or {}),
                         default_variant=default)  # metadata expiry runs on the real clock, as on board
        upload_metadata(target, repo, transport=transport)
        tuf = tuf_repo.describe(repo)
    return {"set": rec, "files": [asdict(f) for f in packed], "reach_files": [asdict(f) for f in cut],
            "sources": sources, "version": version, "default_variant": default, "tuf": tuf}


def upload_metadata(target: GatewayTarget, repo, *, transport: httpx.BaseTransport | None = None) -> None:
    """Upload the repository's metadata: root versions first, timestamp last (a drifter that
    fetches in between sees the old timestamp, hence the old, complete set)."""
    files = tuf_repo.all_metadata(repo)
    order = [n for n in files if n.endswith(".root.json")] + ["targets.json", "snapshot.json", "timestamp.json"]
    with GatewayClient(target.url, target.token, transport=transport, timeout=60) as c:
        for name in order:
            c.put_metadata(name, files[name])


def day_policy_paths(run_dir, variants: list[str] | None = None) -> list[Path]:
    """The policy netCDF files of one day's run directory (``<workspace>/work/<region>/<date>``)
    and its tiled policies' folders (``policies/<variant>/<phase>/policy.json``)."""
    paths = sorted(Path(run_dir, "policies").glob("*.nc"))
    paths += sorted(p.parent for p in Path(run_dir, "policies").glob("*/*/policy.json"))
    if variants:
        return [p for p in paths if str(source_attrs(p).get("path_variant")) in variants]
    return paths
