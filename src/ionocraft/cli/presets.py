"""``ionocraft presets``: the shipped vehicles and their parameters."""

from __future__ import annotations

COMMAND = "presets"
HELP = "list the vehicle presets and their parameters"
ORDER = 90


def add_arguments(parser):
    parser.add_argument("name", nargs="?", help="show one preset in full")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args):
    from ..model.vehicle import available_presets, load_vehicle
    from .common import print_json

    names = [args.name] if args.name else available_presets()
    vehicles = [load_vehicle(n) for n in names]
    if args.json:
        print_json({v.source: {"description": v.description,
                               "parameters": {p.name: {"value": p.value, "unit": p.unit,
                                                       "description": p.description, "source": p.source}
                                              for p in v.parameters.values()}}
                    for v in vehicles})
        return 0
    for v in vehicles:
        if args.name:
            print(v.describe())
        else:
            params = ", ".join(f"{p.name}={p.value:.4g}" for p in v.parameters.values())
            print(f"{v.source:<20} {v.description}\n{'':<20} parameters: {params}")
    return 0
