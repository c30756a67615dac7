"""The model server: Zenoh queryables that hand vehicles the latest promoted model.

``visc/v1/models/{name}/manifest`` answers with an offer (:class:`shared.releases.ModelOffer`):
the latest signed release record of ``name`` (highest sequence, from the catalog) and the
stored signed ``manifest.json`` of the version it names, which must still be promoted (the
edge verifies both and checks the sequence);
``visc/v1/models/{name}/{version}/blob/{index}`` answers with bytes
``[index * blob_size, (index + 1) * blob_size)`` of that version's ``model.safetensors``, for a
promoted version only. An index past the end is ``not_found``; the edge stops once it holds the
manifest's size. :meth:`ModelServer.step` also *puts* the offer on its key whenever the latest
release of a name changes (promotion, rollback, refresh), for subscribers.

Weights are small (a few MiB); the server keeps the last few versions it read in memory, so a
blob request does not re-read the object.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Final, Self

import zenoh

from shared.catalog import Catalog
from shared.catalog.errors import CatalogNotFoundError
from shared.catalog.records import ModelState, ReleaseRecord
from shared.config import MiB
from shared.releases import ModelManifest, ModelOffer, ModelRelease
from shared.store import ObjectStore, model_key, model_manifest_key
from shared.transport.errors import KeySpaceError
from shared.transport.keys import (
    MODEL_BLOB_SELECTOR,
    MODEL_MANIFEST_SELECTOR,
    parse_model_key,
)
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.messages import JSON_ENCODING
from shared.transport.rpc import OnError, Service, serve

DEFAULT_BLOB_SIZE: Final = MiB
_CACHED_VERSIONS: Final = 4


@dataclass(frozen=True)
class ServeStep:
    """One :meth:`ModelServer.step`: which names had a new latest manifest put."""

    outcome: str
    announced: tuple[str, ...] = field(default_factory=tuple)


class ModelServer:
    """Answers manifest and blob queries from the catalog and the store."""

    def __init__(
        self,
        session: zenoh.Session,
        store: ObjectStore,
        catalog: Catalog,
        *,
        blob_size: int = DEFAULT_BLOB_SIZE,
        on_error: OnError | None = None,
    ) -> None:
        if blob_size < 1:
            raise ValueError(f"blob_size must be positive, not {blob_size}")
        self.session = session
        self.store = store
        self.catalog = catalog
        self.blob_size = blob_size
        self.on_error = on_error
        self._services: list[Service] = []
        self._weights: OrderedDict[tuple[str, str], bytes] = OrderedDict()
        self._lock = threading.Lock()
        self._announced: dict[str, int] = {}  # name -> release sequence put

    def start(self) -> Self:
        """Declare both queryables."""
        self._services = [
            serve(self.session, MODEL_MANIFEST_SELECTOR, self.answer, on_error=self.on_error),
            serve(self.session, MODEL_BLOB_SELECTOR, self.answer, on_error=self.on_error),
        ]
        return self

    def answer(self, key: str, _payload: bytes, _attachment: bytes | None) -> bytes:
        """The reply to one query (raising replies an error with the exception's code)."""
        parsed = parse_model_key(key)
        if parsed.kind == "manifest":
            return self.manifest_bytes(parsed.name)
        if parsed.version is None or parsed.index is None:  # pragma: no cover - set for blobs
            raise KeySpaceError(f"{key}: a blob key names a version and an index")
        return self.blob(parsed.name, parsed.version, parsed.index)

    def manifest_bytes(self, name: str) -> bytes:
        """The offer of ``name``: its latest release record and the manifest it names."""
        return self._offer(name)[1]

    def _offer(self, name: str, latest: ReleaseRecord | None = None) -> tuple[int, bytes]:
        """The latest release's sequence and the offer bytes (``latest``: already looked up)."""
        latest = latest or self.catalog.latest_release(name)
        if latest is None:
            raise CatalogNotFoundError(f"model {name} has no promoted version (no release record)")
        record = self.catalog.get_model(name, latest.version)
        if record is None or record.state != ModelState.PROMOTED:
            state = "not registered" if record is None else record.state.value
            raise CatalogNotFoundError(
                f"model {name}: release {latest.sequence} names {latest.version}, which is "
                f"{state}; issue a new release (visc model release)"
            )
        key = model_manifest_key(name, latest.version)
        manifest = ModelManifest.from_json(self.store.get_bytes(key), f"stored manifest {key}")
        release = ModelRelease.from_dict(latest.record, f"release {latest.sequence} of {name}")
        return latest.sequence, ModelOffer(release, manifest).to_json()

    def blob(self, name: str, version: str, index: int) -> bytes:
        """Chunk ``index`` of a promoted version's weights."""
        weights = self._weights_of(name, version)
        start = index * self.blob_size
        if start >= len(weights):
            raise CatalogNotFoundError(
                f"model {name} {version} has {len(weights)} bytes: no blob {index} "
                f"of {self.blob_size} bytes"
            )
        return weights[start : start + self.blob_size]

    def _weights_of(self, name: str, version: str) -> bytes:
        record = self.catalog.get_model(name, version)
        if record is None or record.state != ModelState.PROMOTED:
            state = "not registered" if record is None else record.state.value
            raise CatalogNotFoundError(f"model {name} {version} is not served ({state})")
        with self._lock:
            cached = self._weights.get((name, version))
            if cached is not None:
                self._weights.move_to_end((name, version))
                return cached
        data = self.store.get_bytes(model_key(name, version))
        with self._lock:
            self._weights[(name, version)] = data
            while len(self._weights) > _CACHED_VERSIONS:
                self._weights.popitem(last=False)
        return data

    def step(self) -> ServeStep:
        """Put the offer of every name whose latest release changed since."""
        names = sorted({r.name for r in self.catalog.list_models(state=ModelState.PROMOTED)})
        announced = []
        for name in names:
            latest = self.catalog.latest_release(name)
            if latest is None or self._announced.get(name) == latest.sequence:
                continue
            try:
                sequence, data = self._offer(name, latest)
            except CatalogNotFoundError:
                continue  # its release names a withdrawn version: nothing to announce
            self.session.put(manifest_topic(name), data, encoding=JSON_ENCODING)
            self._announced[name] = sequence
            announced.append(name)
        return ServeStep("announced" if announced else "idle", tuple(announced))

    def close(self) -> None:
        """Undeclare the queryables (before the session closes)."""
        services, self._services = self._services, []
        for service in services:
            service.close()
