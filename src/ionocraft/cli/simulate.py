"""``ionocraft simulate VEHICLE --scenario NAME``: closed-loop (or open-loop) flight."""

from __future__ import annotations

import sys

from .common import (
    add_json_argument,
    add_model_argument,
    add_progress_arguments,
    add_vehicle_arguments,
    add_yes_argument,
    check_figure,
    check_output,
    load_from_args,
    nonnegative_float,
    positive_float,
    positive_int,
    print_json,
    seed,
)

COMMAND = "simulate"
HELP = "simulate a scenario (LQR at hover, thrust limits, Monte Carlo) and plot or export it"
ORDER = 40

_SCENARIOS = ("hover-recovery", "position-step", "yaw-step", "bracket-yaw", "roll-recovery", "flip", "lose-thruster")


def add_arguments(parser):
    add_vehicle_arguments(parser)
    parser.add_argument("--scenario", choices=_SCENARIOS,
                        help="hover-recovery, position-step, yaw-step (90 deg), bracket-yaw "
                             "(open-loop roll/pitch cycling, rigid_body model), roll-recovery (from 120 deg of "
                             "roll, quaternion model) or flip (a full pitch turn, quaternion model, --controller "
                             "geometric, cascaded or mpc) or lose-thruster (thruster 1 off at 0.2 s, detected "
                             "2 ms later; --controller relaxed-hover spins, an LQR reconfigures; quaternion or "
                             "rigid_body model); or fly --thrust-file")
    from ..control import registry

    parser.add_argument("--controller", choices=registry.names(), default=None,
                        help=registry.choices_help() + " (each a module of ionocraft.control.controllers)")
    parser.add_argument("--mpc-horizon", type=positive_int, default=None, metavar="STEPS",
                        help="prediction horizon of --controller mpc (steps of --dt; default 20)")
    parser.add_argument("--thrust-file", metavar="FILE.csv",
                        help="fly open loop with these thrust commands instead of a scenario: CSV with columns "
                             "time_s, thrust_1_N ... thrust_M_N (each row held until the next; or the "
                             "thrust_k_commanded_N columns of a --csv of one vehicle); starts at hover at the origin. "
                             "With --scenario it is an excitation added to the controller's command (any "
                             "--controller)")
    parser.add_argument("--thrust-interpolation", choices=("previous", "linear"), default="previous",
                        help="between the rows of --thrust-file: hold the previous row (default) or interpolate")
    parser.add_argument("--waypoints", metavar="FILE.csv",
                        help="a moving hover reference instead of the scenario's: CSV with time_s and any of x_m, "
                             "y_m, z_m, yaw_rad, each row held until the next; the run lasts until the last row's "
                             "time (unless --duration)")
    parser.add_argument("--initial", action="append", default=[], metavar="STATE=VALUE",
                        help="initial value of a state (SI: m, m/s, rad, rad/s) instead of the scenario's, "
                             "repeatable")
    parser.add_argument("--reference", action="append", default=[], metavar="STATE=VALUE",
                        help="hover reference of a state (x, y, z in m, yaw in rad) instead of the scenario's, "
                             "repeatable")
    add_model_argument(parser, simulation=True)
    parser.add_argument("--duration", type=positive_float, help="simulated time (s); default: the scenario's")
    parser.add_argument("--dt", type=positive_float, default=None,
                        help="RK4 step and control period (s); default the scenario's (1e-3; bracket-yaw: at most "
                             "1/500 of a cycle)")
    parser.add_argument("--method", choices=("rk4", "adaptive"), default="rk4",
                        help="fixed-step compiled RK4 (default) or SciPy solve_ivp (DOP853, control and schedule "
                             "evaluated continuously: the reference)")
    parser.add_argument("--hold", choices=("step", "none"), default=None,
                        help="RK4: 'step' computes the control once per step and holds it (a digital controller at "
                             "1/dt; default for feedback scenarios), 'none' evaluates it at every RK4 stage and an "
                             "open-loop schedule at the stage times (default for bracket-yaw)")
    parser.add_argument("--n", dest="n_vehicles", type=positive_int, default=1,
                        help="number of vehicles (Monte Carlo with the error options below)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the random errors and sensor noise")
    parser.add_argument("--thrust-gain-std", type=nonnegative_float, default=0.0,
                        help="relative std of each thruster's thrust mismatch gain")
    parser.add_argument("--mass-std", type=nonnegative_float, default=0.0, help="relative std of the plant mass")
    parser.add_argument("--inertia-std", type=nonnegative_float, default=0.0,
                        help="relative std of each plant inertia")
    parser.add_argument("--damping", action="append", default=[], metavar="AXIS=VALUE",
                        help="plant damping (x, y, z in N s/m; roll, pitch, yaw in N m s/rad) instead of the "
                             "vehicle file's, repeatable; the controller keeps the nominal model")
    parser.add_argument("--sensor-noise", action="append", default=[], metavar="STATE=STD",
                        help="measurement noise std of a state (SI units), repeatable; STATE=all for every state")
    parser.add_argument("--actuation", choices=("thrust", "voltage", "current"), default="thrust",
                        help="command thrust directly, or as each thruster's supply voltage or current "
                             "(needs [electrical] data)")
    parser.add_argument("--actuator-time-constant", type=nonnegative_float, default=None, metavar="SECONDS",
                        help="thrusters respond as a first-order lag with this time constant (s), instead of the "
                             "vehicle file's [actuator] table (0: instantaneous)")
    parser.add_argument("--thrust-rate-limit", type=positive_float, default=None, metavar="N_PER_S",
                        help="largest rate of change of each thruster's thrust (N/s), instead of the vehicle "
                             "file's [actuator] table")
    parser.add_argument("--voltage-slew-rate", type=positive_float, default=None, metavar="V_PER_S",
                        help="largest rate of change of each EHD supply's voltage (V/s; with --actuation voltage "
                             "or current), instead of the vehicle file's [actuator] table")
    parser.add_argument("--wind", metavar="VX,VY,VZ", default=None,
                        help="steady wind velocity (m/s, world frame), acting through the drag (damping) terms, "
                             "instead of the vehicle file's [wind] table")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="a thruster fault in flight, e.g. thruster=2,kind=off,at=0.5; kinds: off, stuck "
                             "(value= thrust in N), gain (value= fraction left), arcing (rate= events/s, duration= "
                             "s of each dropout, random per vehicle from --seed); until= ends it; repeatable; the "
                             "controller does not know, unless --detect-delay (docs/faults.md)")
    parser.add_argument("--fault-file", default=None, metavar="FILE.toml",
                        help="faults as [[fault]] tables of the same keys (with --fault: both apply), and "
                             "detection_delay = S (s) for --detect-delay")
    parser.add_argument("--detect-delay", type=float, default=None, metavar="S",
                        help="the controller learns S seconds after an off fault starts that the thruster is lost: "
                             "the allocator drops it, the LQRs switch to the gain of the remaining thrusters, "
                             "relaxed-hover to its spinning law (default: never, an unaware controller)")
    parser.add_argument("--gust", metavar="VX,VY,VZ", default=None,
                        help="a 1-cosine gust with this peak velocity (m/s, world frame) on top of the wind, "
                             "from --gust-start for --gust-duration, instead of the vehicle file's [wind] gust")
    parser.add_argument("--gust-start", type=nonnegative_float, default=None, metavar="SECONDS",
                        help="when the --gust begins (s; default 0)")
    parser.add_argument("--gust-duration", type=positive_float, default=None, metavar="SECONDS",
                        help="how long the --gust lasts (s; required with --gust)")
    parser.add_argument("--controllable-subsystem", action="store_true",
                        help="if the linearization is uncontrollable, design the LQR on its controllable part")
    parser.add_argument("--q", action="append", default=[], metavar="STATE=WEIGHT",
                        help="LQR state weight (overrides Bryson's default), repeatable")
    parser.add_argument("--r", type=positive_float, help="LQR thrust weight (1/N^2) for every thruster")
    parser.add_argument("--record-every", type=positive_int, default=None, metavar="K",
                        help="record every K-th step (default 1, or what keeps the records under ~480 MB)")
    parser.add_argument("--plot", metavar="FILE", help="states and thrusts against time (.png, .pdf, .svg, ...)")
    parser.add_argument("--path-plot", metavar="FILE", help="3D path (.png, .pdf, .svg, ...)")
    parser.add_argument("--spin-plot", metavar="FILE",
                        help="a run that loses a thruster: position error, spin rate, thrusts and tilt of the spin "
                             "axis against time (.png, .pdf, .svg, ...)")
    parser.add_argument("--animate", metavar="FILE.gif", help="animation of the vehicle (GIF)")
    parser.add_argument("--csv", metavar="FILE",
                        help="time series as CSV (several vehicles: long format, first column 'vehicle')")
    parser.add_argument("--summary-csv", metavar="FILE",
                        help="one CSV row per vehicle: its sampled plant parameters and metrics")
    parser.add_argument("--npz", metavar="FILE",
                        help="every array of every vehicle, plant parameters, metrics and statistics as NPZ")
    add_yes_argument(parser)
    add_progress_arguments(parser)
    add_json_argument(parser)


def damping_overrides(vehicle, items):
    """The vehicle's damping (6,) with the ``AXIS=VALUE`` items of ``--damping`` in, or None without items."""
    from ..errors import ParameterError
    from ..model.states import DAMPING_NAMES

    if not items:
        return None
    damping = vehicle.damping.copy()
    for name, value in _assignments(items, "--damping").items():
        if name not in DAMPING_NAMES:
            raise ParameterError(f"--damping: unknown axis {name!r}; axes are {', '.join(DAMPING_NAMES)}")
        damping[DAMPING_NAMES.index(name)] = value
    return damping


def _assignments(items, what):
    """The ``NAME=VALUE`` items of option `what` as finite numbers >= 0 (each name once)."""
    from ..errors import ParameterError
    from ..model.vehicle import parse_assignments

    out = {}
    for name, value in parse_assignments(items, what).items():
        try:
            out[name] = float(value)
        except ValueError:
            raise ParameterError(f"{what} {name}: {value!r} is not a number") from None
        if not out[name] >= 0 or out[name] == float("inf"):
            raise ParameterError(f"{what} {name}: must be a finite number >= 0, got {value}")
    return out


#: States a hover reference cannot set (hover is level and at rest).
_NOT_A_REFERENCE = ("x_dot", "y_dot", "z_dot", "pitch", "pitch_dot", "roll", "roll_dot", "yaw_dot")


def _state_values(items, option, base):
    """`base` (12,) with the ``STATE=VALUE`` items of `option` set (any finite number, SI)."""
    import math

    from ..errors import ParameterError
    from ..model.states import STATE_NAMES, state_index
    from ..model.vehicle import parse_assignments

    x = base.copy()
    for name, text in parse_assignments(items, option).items():
        if name not in STATE_NAMES:
            raise ParameterError(f"{option}: unknown state {name!r}; states are {', '.join(STATE_NAMES)}")
        try:
            value = float(text)
        except ValueError:
            raise ParameterError(f"{option} {name}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise ParameterError(f"{option} {name}: must be a finite number, got {text}")
        x[state_index(name)] = value
    return x


def _noise(items):
    import numpy as np

    from ..model.states import N_STATES, state_index

    values = _assignments(items, "--sensor-noise")
    if not values:
        return None
    noise = np.full(N_STATES, values.pop("all", 0.0))     # all=STD first: a state given by name keeps its own
    for name, std in values.items():
        noise[state_index(name)] = std
    return noise


def _check_outputs(args):
    """Check every output path before computing (extension, folder can be created and written)."""
    check_figure(args.plot, "--plot")
    check_figure(args.path_plot, "--path-plot")
    check_figure(args.spin_plot, "--spin-plot")
    for option, path, ext in (("--animate", args.animate, "gif"), ("--csv", args.csv, "csv"),
                              ("--summary-csv", args.summary_csv, "csv"), ("--npz", args.npz, "npz")):
        check_output(path, option, (ext,))


def run(args):
    from ..errors import ParameterError
    from ..model.states import state_index
    from ..simulation import Uncertainty, simulate
    from ..simulation.scenarios import get_scenario

    if args.scenario is None and args.thrust_file is None:
        raise ParameterError("simulate needs --scenario NAME or --thrust-file FILE.csv (with --scenario: an "
                             "excitation added to its controller); scenarios: " + ", ".join(_SCENARIOS))
    if args.thrust_file is not None and args.scenario is None and (
            args.q or args.r is not None or args.controllable_subsystem or args.controller is not None
            or args.mpc_horizon is not None):
        raise ParameterError("--thrust-file alone flies open loop: --controller, --mpc-horizon, --q, --r and "
                             "--controllable-subsystem need a --scenario (the thrust is then its excitation)")
    _check_outputs(args)
    vehicle = load_from_args(args)
    thrust = None
    if args.thrust_file is not None:
        import numpy as np

        from ..simulation.thrust_input import read_thrust_file

        thrust = read_thrust_file(args.thrust_file, vehicle.n_thrusters, args.thrust_interpolation)
        base_x0 = base_ref = np.zeros(12)
    if args.scenario is not None:
        scen = get_scenario(args.scenario)
        base_x0, base_ref = scen.x0(), scen.x_ref()
    actuator = None
    if (args.actuator_time_constant is not None or args.thrust_rate_limit is not None
            or args.voltage_slew_rate is not None):
        from ..model.actuators import ActuatorModel, actuator_model

        file_model = actuator_model(vehicle) or ActuatorModel()
        actuator = ActuatorModel(
            time_constant=file_model.time_constant if args.actuator_time_constant is None
            else args.actuator_time_constant,
            rate_limit=file_model.rate_limit if args.thrust_rate_limit is None else args.thrust_rate_limit,
            voltage_slew_rate=(file_model.voltage_slew_rate if args.voltage_slew_rate is None
                               else args.voltage_slew_rate),
            source="command line (--actuator-time-constant, --thrust-rate-limit, --voltage-slew-rate)")
    wind = None if args.wind is None else _velocity(args.wind, "--wind")
    gust = None
    if args.gust is not None:
        if args.gust_duration is None:
            raise ParameterError("--gust needs --gust-duration SECONDS (and --gust-start SECONDS, default 0)")
        from ..model.environment import Gust

        gust = Gust(velocity=_velocity(args.gust, "--gust"), start=args.gust_start or 0.0,
                    duration=args.gust_duration)
    elif args.gust_start is not None or args.gust_duration is not None:
        raise ParameterError("--gust-start and --gust-duration go with --gust VX,VY,VZ")
    faults = None
    detect_delay = args.detect_delay
    if args.fault or args.fault_file:
        from ..model.faults import parse_fault, read_fault_file

        faults = [parse_fault(text) for text in args.fault]
        if args.fault_file:
            in_file, file_delay = read_fault_file(args.fault_file, with_delay=True)
            faults += in_file
            if args.detect_delay is None:
                detect_delay = file_delay
    initial = _state_values(args.initial, "--initial", base_x0) if args.initial else None
    for item in args.reference:
        name = item.split("=", 1)[0].strip()
        if name in _NOT_A_REFERENCE:
            raise ParameterError(f"--reference {name}: a hover reference sets only x, y, z (m) and yaw (rad); "
                                 f"at hover every velocity, rate, pitch and roll is 0")
    reference = _state_values(args.reference, "--reference", base_ref) if args.reference else None
    waypoints = None
    if args.waypoints is not None:
        if args.reference:
            raise ParameterError("give --reference or --waypoints, not both")
        from ..simulation.reference import read_waypoint_file

        waypoints = read_waypoint_file(args.waypoints)
    q = _assignments(args.q, "--q")
    for name in q:
        state_index(name)
    uncertainty = Uncertainty(thrust_gain_std=args.thrust_gain_std, mass_std=args.mass_std,
                              inertia_std=args.inertia_std)
    damping = damping_overrides(vehicle, args.damping)
    result = simulate(vehicle, scenario=args.scenario, thrust=thrust, initial_state=initial, reference=reference,
                      controller=args.controller or "lqr", mpc_horizon=args.mpc_horizon, actuator=actuator,
                      waypoints=waypoints, wind=wind, gust=gust, faults=faults, detection_delay=detect_delay,
                      duration=args.duration, dt=args.dt, model=args.model,
                      method=args.method, hold=args.hold, n_vehicles=args.n_vehicles, Q=q or None,
                      R=args.r, controllable_subsystem=args.controllable_subsystem, damping=damping,
                      sensor_noise_std=_noise(args.sensor_noise), uncertainty=uncertainty, seed=args.seed,
                      actuation=args.actuation, record_every=args.record_every, progress=args.progress,
                      allow_long=args.yes)
    written = []
    if args.csv:
        result.to_csv(args.csv, progress=args.progress)
        written.append(args.csv)
    if args.summary_csv:
        result.to_summary_csv(args.summary_csv)
        written.append(args.summary_csv)
    if args.npz:
        result.to_npz(args.npz)
        written.append(args.npz)
    if args.spin_plot:
        from ..simulation.spin_figure import plot_spin

        plot_spin(result, args.spin_plot)
        written.append(args.spin_plot)
    if args.plot or args.path_plot or args.animate:
        from ..simulation import animation, figures

        if args.plot:
            figures.plot_time_series(result, args.plot)
            written.append(args.plot)
        if args.path_plot:
            figures.plot_path_3d(result, args.path_plot)
            written.append(args.path_plot)
        if args.animate:
            animation.animate(result, vehicle, args.animate)
            written.append(args.animate)
    summary = result.summary(0)
    if result.n_vehicles > 1:
        # the keys above are vehicle 0's (one draw of the batch); the batch's are under monte_carlo
        summary["vehicle_index"] = 0
        summary["n_vehicles"] = result.n_vehicles
        summary["monte_carlo"] = result.monte_carlo_summary()
    summary["files"] = written
    summary["provenance"] = result.provenance
    warnings = list(summary["warnings"])
    if result.n_vehicles > 1:
        run_wide = result.run_warnings()
        warnings = ([f"vehicle 0: {w}" for w in warnings if w not in run_wide] + run_wide
                    + summary["monte_carlo"]["warnings"])
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    sys.stderr.flush()
    if args.json:
        print_json(summary)
    else:
        _print_text(result, summary)
    return 0


def _velocity(text, option):
    """Three finite numbers VX,VY,VZ (m/s) of an option, or a one-line error."""
    import math

    from ..errors import ParameterError

    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ParameterError(f"{option} expects three numbers VX,VY,VZ (m/s), got {text!r}") from None
    if len(values) != 3 or not all(math.isfinite(w) for w in values):
        raise ParameterError(f"{option} expects three finite numbers VX,VY,VZ (m/s), got {text!r}")
    return values


def _g(value):
    return "-" if value is None else f"{value:.3g}"


def _print_text(result, s):
    import math

    fin = s["final_state"]
    thrust = s["provenance"]["settings"].get("thrust")
    hold = "" if s["method"] != "rk4" else (", control held over each step" if s["hold"] == "step"
                                             else ", control at every stage")
    ctrl = s["provenance"]["settings"].get("controller")
    from ..control.registry import names

    ctrl = f"{ctrl}, " if ctrl in names() else ""
    lines = [f"{s['vehicle']}: scenario {s['scenario']} ({ctrl}{s['model']} model, {s['method']}{hold}, "
             f"dt {s['dt']:g} s, {s['duration']:g} s)",
             *([f"  thrust: open loop from {thrust['source']} ({thrust['rows']} rows, {thrust['interpolation']} "
                f"between rows)"] if thrust else []),
             f"  stop reason: {s['stop_reason']}",
             "  final state: " + ", ".join(f"{k} {v:+.4g}" for k, v in fin.items()),
             f"  max |yaw error| {math.degrees(s['max_abs_yaw_error'] or 0):.2f} deg, final "
             f"{math.degrees(s['final_abs_yaw_error'] or 0):.2f} deg; max |pitch|, |roll| "
             f"{math.degrees(s['max_abs_attitude'] or 0):.2f} deg",
             *([f"  max tilt (body z from up) {math.degrees(s['max_tilt']):.1f} deg"]
               if s.get("max_tilt") is not None else []),
             f"  target reached: {'yes' if s['target_reached'] else 'NO'}; settling time: "
             + (f"{s['settling_time']:.4g} s" if s["settling_time"] is not None else "not settled"),
             f"  ({s['settling_definition']})",
             f"  time at a thrust limit: {100 * s['saturated_fraction']:.2f} % (per thruster: "
             + ", ".join(f"{100 * f:.2f} %" for f in s["saturated_fraction_per_thruster"]) + ")"]
    if "monte_carlo" in s:
        mc = s["monte_carlo"]
        pos = mc["final_position_error_m"]
        settle = mc["settling_time_s"]
        lines.append(f"  Monte Carlo: {mc['completed']} of {mc['n_vehicles']} completed, {mc['target_reached']} "
                     f"reached the target; final position error median {_g(pos['median'])} m, p95 "
                     f"{_g(pos['p95'])} m, max {_g(pos['max'])} m; settling time median {_g(settle['median'])} s, "
                     f"p95 {_g(settle['p95'])} s ({mc['settled']} settled)")
    for path in s["files"]:
        lines.append(f"  wrote {path}")
    print("\n".join(lines))
    sys.stdout.flush()
