"""``visc store``: list, inspect, fetch and add objects in the configured object store."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from shared.cli import settings_from_args
from shared.store import ObjectInfo, ObjectNotFoundError, open_store


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``visc store ls|head|get|put``."""
    parser = subparsers.add_parser("store", help="list, inspect, fetch or add stored objects")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    ls = verbs.add_parser("ls", help="objects under a key prefix, sorted")
    ls.add_argument("prefix", nargs="?", default="")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=run_ls)
    head = verbs.add_parser("head", help="size, sha256 and metadata of one object")
    head.add_argument("key")
    head.set_defaults(func=run_head)
    get = verbs.add_parser("get", help="copy an object to a file (sha256 verified)")
    get.add_argument("key")
    get.add_argument("path", type=Path)
    get.set_defaults(func=run_get)
    put = verbs.add_parser("put", help="store a file under a new key (write-once)")
    put.add_argument("path", type=Path)
    put.add_argument("key")
    put.set_defaults(func=run_put)


def _describe(info: ObjectInfo) -> dict[str, object]:
    return {
        "key": info.key,
        "size": info.size,
        "sha256": info.sha256,
        "created": info.created.isoformat(),
        "metadata": dict(info.metadata),
    }


def run_ls(args: argparse.Namespace) -> int:
    """List objects under a prefix."""
    with open_store(settings_from_args(args).store) as store:
        infos = list(store.list(args.prefix))
    if args.json:
        print(json.dumps([_describe(info) for info in infos], indent=2))
    else:
        for info in infos:
            print(f"{info.size:>12}  {info.sha256[:12]}  {info.key}")
    return 0


def run_head(args: argparse.Namespace) -> int:
    """Describe one object; a missing one is NotFound (exit 4)."""
    with open_store(settings_from_args(args).store) as store:
        info = store.head(args.key)
    if info is None:
        raise ObjectNotFoundError(f"no object {args.key} in the store")
    print(json.dumps(_describe(info), indent=2))
    return 0


def run_get(args: argparse.Namespace) -> int:
    """Fetch an object into a file."""
    with open_store(settings_from_args(args).store) as store:
        info = store.get_file(args.key, args.path)
    print(f"{info.key} -> {args.path} ({info.size} bytes, sha256 {info.sha256})")
    return 0


def run_put(args: argparse.Namespace) -> int:
    """Store a file; an existing key with other content is refused (exit 6)."""
    with open_store(settings_from_args(args).store) as store:
        info = store.put_file(args.key, args.path)
    print(f"{args.path} -> {info.key} ({info.size} bytes, sha256 {info.sha256})")
    return 0
