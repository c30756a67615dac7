"""Release records: the signed "this is the latest" statements vehicles check for freshness.

Every change of what a model's vehicles should run is a new release with the next sequence
number from the catalog (:meth:`shared.catalog.Catalog.issue_release`): a promotion, an
operator's rollback (a new release naming the older version, so it outranks the withdrawn
one), or a refresh of the same version when releases expire (``ttl_s``). The record binds the
sha256 of the version's stored canonical manifest, so the manifest served beside it cannot be
swapped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from shared.catalog import Catalog, ReleaseRecord
from shared.catalog.errors import CatalogNotFoundError
from shared.releases import ModelManifest, ModelRelease, manifest_digest, sign_release, utc_stamp
from shared.store import ObjectStore, model_manifest_key
from trainer.publishing.errors import ReleaseInputError


def issue_release(
    catalog: Catalog,
    store: ObjectStore,
    name: str,
    private_key: bytes,
    *,
    version: str | None = None,
    ttl_s: float | None = None,
    now: Callable[[], float] = time.time,
) -> ReleaseRecord:
    """Sign and store the next release of ``name``, naming ``version`` (default: the latest
    promoted one); with ``ttl_s`` the record expires that many seconds after it is issued.

    Raises:
        CatalogNotFoundError: nothing promoted to release.
        IllegalTransitionError: ``version`` is not promoted.
    """
    if ttl_s is not None and not (math.isfinite(ttl_s) and ttl_s >= 1):
        raise ReleaseInputError(f"release expiry must be at least 1 s, not {ttl_s!r}")
    if version is None:
        latest = catalog.latest_promoted(name)
        if latest is None:
            raise CatalogNotFoundError(f"model {name} has no promoted version to release")
        version = latest.version
    key = model_manifest_key(name, version)
    manifest = ModelManifest.from_json(store.get_bytes(key), f"stored manifest {key}")
    digest = manifest_digest(manifest)

    def make(sequence: int, _issued: float) -> Mapping[str, Any]:
        issued_s = math.floor(now())
        release = ModelRelease(
            name=name,
            version=manifest.version,
            sequence=sequence,
            manifest_sha256=digest,
            issued_at=utc_stamp(issued_s),
            expires_at="" if ttl_s is None else utc_stamp(issued_s + math.ceil(ttl_s)),
        )
        return sign_release(release, private_key).to_dict()

    return catalog.issue_release(name, manifest.version, make)


def ensure_release(
    catalog: Catalog,
    store: ObjectStore,
    name: str,
    private_key: bytes,
    *,
    ttl_s: float | None = None,
    now: Callable[[], float] = time.time,
) -> ReleaseRecord | None:
    """Issue a release when the latest promoted version is not what the latest release names
    (after a promotion or rollback, or a publish that crashed before its release); None when
    nothing is promoted."""
    latest = catalog.latest_promoted(name)
    if latest is None:
        return None
    current = catalog.latest_release(name)
    if current is not None and current.version == latest.version:
        return current
    return issue_release(
        catalog, store, name, private_key, version=latest.version, ttl_s=ttl_s, now=now
    )
