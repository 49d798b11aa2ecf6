"""``ionocraft presets``: the shipped vehicles and their parameters, and a vehicle file written from one."""

from __future__ import annotations

import sys

from .common import add_vehicle_arguments

COMMAND = "presets"
HELP = "list the vehicle presets and their parameters, or write one back as a file with --set applied"
ORDER = 90


def add_arguments(parser):
    add_vehicle_arguments(parser, optional=True)      # VEHICLE (one preset or file in full) and --set
    parser.add_argument("--export", metavar="FILE.toml",
                        help="write VEHICLE's file with every --set applied (comments, units and "
                             "sources kept; the changed parameters' sources say what set them)")
    parser.add_argument("--px4", metavar="FILE.params",
                        help="write VEHICLE's PX4 control-allocation parameters (CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ, "
                             "AX/AY/AZ, CT, KM in PX4's front-right-down frame) as a QGroundControl .params file")
    parser.add_argument("--px4-order", choices=("ours", "px4"), default="ours",
                        help="with --px4: the rotor numbering; 'ours' (default): PX4 ROTORn is our thruster n+1; "
                             "'px4': a quad X renumbered to PX4's Quad X motor order (1 front right, 2 rear left, "
                             "3 front left, 4 rear right), the mapping printed")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args):
    from ..errors import ParameterError
    from ..model.vehicle import available_presets, load_vehicle, parse_assignments
    from .common import check_output, print_json

    if args.px4_order != "ours" and args.px4 is None:
        raise ParameterError("--px4-order goes with --px4 FILE.params")
    if args.export is not None or args.px4 is not None or args.overrides:
        if not args.vehicle:
            raise ParameterError("--export, --px4 and --set need a preset name or a vehicle file: "
                                 "ionocraft presets VEHICLE --set NAME=VALUE --export FILE.toml")
        if args.export is None and args.px4 is None:
            raise ParameterError("--set needs --export FILE.toml or --px4 FILE.params here (to use the values in "
                                 "a command, give --set to that command)")
        return _export(args, load_vehicle, parse_assignments, check_output, print_json)
    names = [args.vehicle] if args.vehicle else available_presets()
    vehicles = [load_vehicle(n) for n in names]
    if args.json:
        print_json({v.source: {"description": v.description,
                               "parameters": {p.name: {"value": p.value, "unit": p.unit,
                                                       "description": p.description, "source": p.source}
                                              for p in v.parameters.values()}}
                    for v in vehicles})
        return 0
    for v in vehicles:
        if args.vehicle:
            print(v.describe())
        else:
            params = ", ".join(f"{p.name}={p.value:.4g}" for p in v.parameters.values())
            print(f"{v.source:<20} {v.description}\n{'':<20} parameters: {params}")
    return 0


def _export(args, load_vehicle, parse_assignments, check_output, print_json):
    from ..io.outputs import atomic_write, provenance
    from ..model.export import export_vehicle_file, px4_params_text, px4_quad_x_mapping
    from .common import warn_inertia

    check_output(args.export, "--export", formats=("toml",))
    check_output(args.px4, "--px4", formats=("params",))
    overrides = parse_assignments(args.overrides)
    base = load_vehicle(args.vehicle)
    vehicle = base.with_parameters(overrides) if overrides else base
    warn_inertia(vehicle)
    report = {"base": args.vehicle}
    said = []
    # both texts are made (and checked) before either file is written
    px4_text = None if args.px4 is None else px4_params_text(
        vehicle, provenance("px4 parameters", vehicle=vehicle,
                            settings={"overrides": overrides, "px4_order": args.px4_order}), order=args.px4_order)
    if args.export is not None:
        record = provenance("vehicle file", vehicle=vehicle, settings={"overrides": overrides})
        done = export_vehicle_file(base, args.export, overrides, record=record)
        changed = done["changed"]
        report.update(path=done["path"], base_sha256=done["base_sha256"],
                      changed={k: {"was": old, "now": new} for k, (old, new) in changed.items()})
        what = ", ".join(f"{k} = {new:.6g} (was {old:.6g})" for k, (old, new) in changed.items()) or "no change"
        said.append(f"wrote {done['path']}: {args.vehicle} with {what}")
    if px4_text is not None:
        def write(tmp):
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(px4_text)

        atomic_write(args.px4, write)
        report["px4"] = args.px4
        mapping = px4_quad_x_mapping(vehicle)
        report["px4_order"] = args.px4_order
        report["px4_quad_x"] = mapping
        said.append(f"wrote {args.px4}: PX4 control allocation of {vehicle.n_thrusters} rotors (FRD frame)"
                    + (", in PX4's Quad X order" if args.px4_order == "px4" else ""))
        for line in mapping["text"] if mapping["quad_x"] else ():
            print(f"note: PX4 Quad X: {line}", file=sys.stderr)
    if args.json:
        print_json(report)
        return 0
    print("\n".join(said))
    return 0
