"""``visc vehicle``: provision vehicles (key pairs, catalog registration, edge settings), list,
disable, and set whether a vehicle uploads its logs.

``add --no-upload`` registers a vehicle in the no-upload fleet mode and ``set ID --uploads
off|on`` switches it (docs/privacy.md): ingest refuses the logs of a vehicle whose uploads are
off, and its edge settings (``--model``) say ``uploads = false`` so the vehicle never sends any.

With ``--model NAME`` (``add``, or ``provision`` for a registered vehicle) the vehicle is also
given an edge settings file (TOML, ``--settings-out``) naming it, the model and, as
``model_min_release``, the fleet's current release sequence of that model from the catalog: the
vehicle refuses any release record below it, so its first boot does not trust whatever old,
validly signed record it is offered first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ingest.settings import IngestSettings
from shared.catalog import Catalog, Vehicle, open_catalog
from shared.cli import fail, settings_from_args
from shared.errors import NotFoundError
from shared.ids import model_name
from shared.protocol import generate_keypair, save_private_key


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc vehicle add|provision|list|disable|enable|set``."""
    parser = subparsers.add_parser("vehicle", help="provision and manage vehicles")
    commands = parser.add_subparsers(dest="vehicle_command", metavar="ACTION", required=True)
    add = commands.add_parser(
        "add",
        help="register a vehicle: generate its key pair (or take --public-key)",
        description=(
            "Generate an ed25519 key pair for the vehicle, register the public key in the "
            "catalog and write the private key (mode 0600) to --key-out, to be installed on "
            "the vehicle. With --public-key, register an existing key instead."
        ),
    )
    add.add_argument("vehicle_id")
    add.add_argument("--key-out", type=Path, help="private key file (default VEHICLE.key)")
    add.add_argument("--public-key", metavar="HEX", help="register this public key instead")
    add.add_argument("--description", default="")
    add.add_argument(
        "--no-upload", dest="uploads", action="store_false",
        help="the no-upload fleet mode: ingest refuses this vehicle's logs (docs/privacy.md)",
    )  # fmt: skip
    _model_options(add)
    add.set_defaults(func=run_add)
    provision = commands.add_parser(
        "provision",
        help="write a registered vehicle's edge settings with its model's minimum release",
    )
    provision.add_argument("vehicle_id")
    _model_options(provision, required=True)
    provision.set_defaults(func=run_provision)
    listing = commands.add_parser("list", help="list the registered vehicles")
    listing.add_argument("--json", action="store_true", help="one JSON object per line")
    listing.set_defaults(func=run_list)
    for name, flag in (("disable", True), ("enable", False)):
        sub = commands.add_parser(name, help=f"{name} a vehicle's uploads")
        sub.add_argument("vehicle_id")
        sub.set_defaults(func=run_disable, disabled=flag)
    policy = commands.add_parser(
        "set",
        help="set whether a vehicle uploads its logs",
        description=(
            "--uploads off puts the vehicle in the no-upload fleet mode: ingest refuses its "
            "logs from then on (telemetry and federated updates still flow); set edge.uploads "
            "= false on the vehicle too, so it never sends them."
        ),
    )
    policy.add_argument("vehicle_id")
    policy.add_argument("--uploads", choices=("on", "off"), required=True)
    policy.set_defaults(func=run_set)


def _model_options(parser: argparse.ArgumentParser, required: bool = False) -> None:
    parser.add_argument(
        "--model", required=required, metavar="NAME",
        help="write edge settings for this model, with the fleet's current release as minimum",
    )  # fmt: skip
    parser.add_argument(
        "--settings-out", type=Path, metavar="FILE", help="edge settings file (VEHICLE.edge.toml)"
    )


def _catalog(args: argparse.Namespace) -> Catalog:
    return open_catalog(settings_from_args(args, IngestSettings).catalog)


def _settings_out(args: argparse.Namespace) -> Path:
    """Where the edge settings go; an existing file is never overwritten."""
    out: Path = args.settings_out or Path(f"{args.vehicle_id}.edge.toml")
    if out.exists():
        raise fail(f"{out} exists; remove it or choose another --settings-out")
    return out


def edge_settings(vehicle_id: str, model: str, minimum: int, uploads: bool = True) -> str:
    """The edge settings (TOML) of a provisioned vehicle; JSON strings are TOML strings."""
    return (
        f"# edge settings of vehicle {vehicle_id}, from `visc vehicle provision`\n"
        "[edge]\n"
        f"vehicle = {json.dumps(vehicle_id)}\n"
        f"model_name = {json.dumps(model)}\n"
        f"model_min_release = {minimum}  # refuse model releases below this sequence\n"
        + ("" if uploads else "uploads = false  # the no-upload fleet mode: logs stay here\n")
    )


def write_edge_settings(vehicle: Vehicle, catalog: Catalog, model: str, out: Path) -> int:
    """Write the vehicle's edge settings with ``model``'s latest release sequence (0 before any
    release) as its minimum, and its upload policy; returns that minimum."""
    latest = catalog.latest_release(model)
    minimum = latest.sequence if latest is not None else 0
    try:
        with open(out, "x") as f:
            f.write(edge_settings(vehicle.vehicle_id, model, minimum, vehicle.uploads))
    except FileExistsError as err:
        raise fail(f"{out} exists; remove it or choose another --settings-out") from err
    where = f"release {minimum}" if latest is not None else "0: no release yet"
    print(f"wrote {out}: model {model}, minimum {where}")
    return minimum


def run_add(args: argparse.Namespace) -> int:
    """Register the vehicle; write its private key when one was generated."""
    if args.public_key and args.key_out:
        raise fail("--public-key registers an existing key; there is no private key to write")
    key_out: Path | None = None
    if args.public_key:
        public: str | bytes = args.public_key
        private = None
    else:
        private, public = generate_keypair()
        key_out = args.key_out or Path(f"{args.vehicle_id}.key")
        if key_out.exists():
            raise fail(f"{key_out} exists; remove it or choose another --key-out")
    model = model_name(args.model) if args.model else None
    settings_out = _settings_out(args) if model is not None else None
    catalog = _catalog(args)
    try:
        vehicle = catalog.add_vehicle(
            args.vehicle_id, public, args.description, uploads=args.uploads
        )
        if model is not None and settings_out is not None:
            write_edge_settings(vehicle, catalog, model, settings_out)
    finally:
        catalog.close()
    print(f"registered vehicle {vehicle.vehicle_id} (public key {vehicle.public_key})")
    if private is not None and key_out is not None:
        save_private_key(key_out, private)
        print(f"wrote its private key to {key_out} (mode 0600): install it on the vehicle")
    if not vehicle.uploads:
        print(f"log uploads off: ingest refuses {vehicle.vehicle_id}'s logs (edge.uploads = false)")
    return 0


def run_provision(args: argparse.Namespace) -> int:
    """Write a registered vehicle's edge settings (its model's minimum release)."""
    model = model_name(args.model)
    out = _settings_out(args)
    catalog = _catalog(args)
    try:
        vehicle = catalog.get_vehicle(args.vehicle_id)
        if vehicle is None:
            raise NotFoundError(f"vehicle {args.vehicle_id} is not registered (visc vehicle add)")
        write_edge_settings(vehicle, catalog, model, out)
    finally:
        catalog.close()
    return 0


def run_list(args: argparse.Namespace) -> int:
    """Print every vehicle."""
    catalog = _catalog(args)
    try:
        vehicles = catalog.list_vehicles()
    finally:
        catalog.close()
    for v in vehicles:
        if args.json:
            doc = {"vehicle_id": v.vehicle_id, "public_key": v.public_key,
                   "disabled": v.disabled, "uploads": v.uploads,
                   "description": v.description}  # fmt: skip
            print(json.dumps(doc))
        else:
            state = "disabled" if v.disabled else "enabled"
            uploads = "uploads on" if v.uploads else "uploads off"
            print(f"{v.vehicle_id}\t{state}\t{uploads}\t{v.public_key}\t{v.description}")
    return 0


def run_disable(args: argparse.Namespace) -> int:
    """Disable or enable one vehicle."""
    catalog = _catalog(args)
    try:
        vehicle = catalog.set_vehicle_disabled(args.vehicle_id, args.disabled)
    finally:
        catalog.close()
    print(f"vehicle {vehicle.vehicle_id} {'disabled' if vehicle.disabled else 'enabled'}")
    return 0


def run_set(args: argparse.Namespace) -> int:
    """Switch one vehicle's log uploads on or off."""
    catalog = _catalog(args)
    try:
        vehicle = catalog.set_vehicle_uploads(args.vehicle_id, args.uploads == "on")
    finally:
        catalog.close()
    if vehicle.uploads:
        print(f"vehicle {vehicle.vehicle_id}: log uploads on")
    else:
        print(
            f"vehicle {vehicle.vehicle_id}: log uploads off (ingest refuses its logs; set "
            "edge.uploads = false on the vehicle)"
        )
    return 0
