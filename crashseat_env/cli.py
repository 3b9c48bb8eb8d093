"""The ``crashseat`` command line: ``simulate``, ``evaluate``, ``score``, ``results``, ``validate``, ``reproduce``,
``bench``, ``soak``, ``train`` (the code of train.py, crashseat_env.agents.train) and ``sweep``.

This module owns argument parsing, the printed tables and the JSON / plot
files of the commands; the numbers come from the simulator, the validation
and the benchmark modules.  Files are written atomically (temporary file and
rename), so an interrupted command leaves the previous file or none.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

# Only light modules at the top (NumPy, the parameter tables, the file checks): ``crashseat --help`` and an
# argument error must not pay for SciPy, torch, Stable-Baselines3 or matplotlib; each command imports what it runs.
from crashseat_env.common.io import (atomic_write_text, check_creatable_folder, check_output_file,
                                         check_output_path, check_plot_path, make_output_file_folder,
                                         make_output_folder)
from crashseat_env.physics.params import (ABSORBER_NAMES, ELEMENT_SCALINGS, LEG_NAMES, MR_MAX_FORCE_N,
                                              PRESET_NAMES, STROKE_LIMIT_M, make_params)
from crashseat_env.physics.pulses import NAMED_PULSES, G


def _split(value: str, option: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise ValueError(f"{option} needs a comma list of values, got an empty list {value!r}")
    return items


def _floats(value: str, option: str) -> list[float]:
    try:
        return [float(v) for v in _split(value, option)]
    except ValueError as exc:
        if "comma list" in str(exc):
            raise
        raise ValueError(f"{option} must be a comma list of numbers, got {value!r}") from None


def _simulate(args) -> int:
    if args.json:
        check_output_path(args.json)
    if args.plot:
        check_plot_path(args.plot)
    _check_plot_flags(args, "--plot", args.plot, ("units", "dpi"))
    occupants = _split(args.occupant, "--occupant")
    equipment = _floats(args.equipment, "--equipment")
    pulses = _split(args.pulse, "--pulse")
    grid = [(o, p, e) for o in occupants for p in pulses for e in equipment]
    if args.absorber == "passive" and args.force is not None:
        raise ValueError("--force is the constant MREA command; use it with --absorber mrea")
    if args.absorber == "mrea" and args.force is None:
        raise ValueError(f"--absorber mrea needs --force N (the constant command in newtons, 0-{MR_MAX_FORCE_N:g})")
    force = 0.0 if args.force is None else float(args.force)
    if not np.isfinite(force) or not 0.0 <= force <= MR_MAX_FORCE_N:
        raise ValueError(f"--force must be a finite command between 0 and {MR_MAX_FORCE_N:g} N, got {args.force!r}")
    params = make_params(occupant=[g[0] for g in grid], pulse=[g[1] for g in grid],
                         equipment_kg=[g[2] for g in grid], absorber=args.absorber, leg=args.leg,
                         equipment_thorax_fraction=EQUIPMENT_PLACES[args.equipment_on],
                         element_scaling=args.element_scaling)
    # the simulator (SciPy) once the arguments are known good
    from crashseat_env.physics.injury import LBF, summary_records
    from crashseat_env.physics.rollout import rollout

    result = rollout(params, force_N=force, dt=args.dt, horizon_s=args.horizon, record=args.plot is not None)
    records = summary_records(result.summary, params, dt=result.model.dt)
    header = (f"{'occupant':>9} {'pulse':>7} {'equip kg':>8} {'peak lumbar N':>13} {'lbf':>7} {'IARV N':>7} "
              f"{'ratio':>6} {'stroke mm':>9} {'end-stop':>8} {'DRIseat':>7} {'DRIpelv':>7} {'max EA kN':>9}")
    print(f"absorber: {args.absorber}" + (f" at {force:.0f} N" if args.absorber == "mrea" else
                                          f" (fixed load {params.flea_load_N[0]:.0f} N)") + f", leg: {args.leg}"
          + f", equipment on the {args.equipment_on}"
          + ("" if args.element_scaling == "report" else f", body elements scaled: {args.element_scaling}"))
    print(header)
    for r in records:
        print(f"{r['occupant']:>9} {r['pulse']:>7} {r['equipment_kg']:>8.1f} {r['peak_lumbar_N']:>13.0f} "
              f"{r['peak_lumbar_N'] / LBF:>7.0f} {r['iarv_N']:>7.0f} {r['lumbar_iarv_ratio']:>6.3f} "
              f"{1000 * r['stroke_max_m']:>9.1f} {('HIT' if r['end_stop_hit'] else 'no'):>8} {r['dri_seat']:>7.1f} "
              f"{r['dri_pelvis']:>7.1f} {r['ea_force_max_N'] / 1000:>9.2f}")
    if args.json:
        payload = {"command": "simulate", "absorber": args.absorber, "force_N": force, "dt_s": result.model.dt,
                   "equipment_on": args.equipment_on, "results": records}
        atomic_write_text(args.json, json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.plot:
        _plot_histories(result, records, args.plot, units=args.units or "kN", dpi=args.dpi)
        print(f"wrote {args.plot}")
    return 0


#: ``--equipment-on`` choices and the share of the equipment mass each puts on the thorax.
EQUIPMENT_PLACES = {"thorax": 1.0, "seat": 0.0}


#: Resolution of PNG plots when ``--dpi`` is not given (crashseat_env.evaluation.evaluate.DEFAULT_DPI).
DEFAULT_DPI = 200


def _check_plot_flags(args, plot_option: str, plot_target, names) -> None:
    """The figure flags need the plot flag, and valid values (a one-line ``ValueError`` naming the flag)."""
    given = [n for n in names if getattr(args, n) is not None]
    if given and not plot_target:
        flags = ", ".join("--" + n.replace("_", "-") for n in given)
        raise ValueError(f"{flags} appl{'ies' if len(given) == 1 else 'y'} to the plots; give {plot_option} too")
    if args.dpi is not None and not (np.isfinite(args.dpi) and 50 <= args.dpi <= 1200):
        raise ValueError(f"--dpi must be between 50 and 1200, got {args.dpi:g}")
    if args.dpi is None:
        args.dpi = DEFAULT_DPI


def _plot_case(value, pulses, equipment):
    """``--plot-case PULSE[,EQUIPMENT]`` -> (pulse as given in --pulses, equipment kg or None); None if not given."""
    if value is None:
        return None
    pulse, _, eq = value.rpartition(",") if "," in value else (value, "", "")
    pulse, eq = pulse.strip(), eq.strip()
    if pulse not in pulses:
        raise ValueError(f"--plot-case {value!r}: pulse {pulse!r} is not one of --pulses ({', '.join(pulses)})")
    if not eq:
        return pulse, None
    try:
        kg = float(eq)
    except ValueError:
        raise ValueError(f"--plot-case {value!r}: the equipment must be a number of kg, got {eq!r}") from None
    if kg not in equipment:
        raise ValueError(f"--plot-case {value!r}: equipment {kg:g} kg is not one of --equipment "
                         f"({', '.join(f'{e:g}' for e in equipment)})")
    return pulse, kg


def _any_mrea(result) -> bool:
    """Whether any system of a rollout drives the MREA (its force limit is then drawn)."""
    return bool(np.any(result.model.is_mrea))


def _plot_histories(result, records, path, units: str = "kN", dpi: float = DEFAULT_DPI) -> None:
    """``simulate --plot``: lumbar load, stroke, absorber force and seat / floor acceleration against time, every
    system of the run; forces in ``units`` (kN or lbf), the format from ``path``'s suffix, sized for a paper's
    text width.  Reference lines: each occupant's IARV (dotted, in its colour), the 381 mm stroke limit and, with
    the MREA, the MR force limit (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from crashseat_env.evaluation.evaluate import (FORCE_UNITS, TEXT_WIDTH_IN, figure_style, format_force,
                                                       save_figure)

    scale = FORCE_UNITS[units]
    h = result.history
    t_ms = 1000 * h["t_s"][:, 0]
    with figure_style():
        fig, axes = plt.subplots(2, 2, figsize=(TEXT_WIDTH_IN, 4.8), sharex=True, layout="constrained")
        (a_lumbar, a_stroke), (a_force, a_acc) = axes
        for i, r in enumerate(records):
            label = f"{r['occupant']} {r['pulse']} +{r['equipment_kg']:g} kg"
            colour = f"C{i % 10}"
            a_lumbar.plot(t_ms, scale * h["lumbar_N"][:, i], color=colour, label=label)
            a_stroke.plot(t_ms, 1e3 * h["stroke_m"][:, i], color=colour)
            a_force.plot(t_ms, scale * h["ea_force_N"][:, i], color=colour)
            a_acc.plot(t_ms, h["seat_acc_mps2"][:, i] / G, color=colour)
        iarvs = {}
        for i, r in enumerate(records):
            iarvs.setdefault(r["iarv_N"], []).append(i)
        for iarv, systems in iarvs.items():  # one line per IARV: in its system's colour, grey when shared
            colour = f"C{systems[0] % 10}" if len(systems) == 1 else "0.3"
            a_lumbar.axhline(iarv * scale, ls=":", lw=1, color=colour)
            a_lumbar.annotate(" / ".join(dict.fromkeys(records[i]["occupant"] for i in systems)), (1, iarv * scale),
                              xycoords=("axes fraction", "data"), xytext=(-2, 1.5), textcoords="offset points",
                              ha="right", va="bottom", fontsize=6.5, color=colour)
        handles = list(a_lumbar.get_legend_handles_labels()[0])
        handles.append(Line2D([], [], color="0.3", ls=":", lw=1, label="IARV of each occupant (dotted)"))
        a_lumbar.set_ylim(top=1.1 * max(np.nanmax(scale * h["lumbar_N"]), max(r["iarv_N"] for r in records) * scale))
        a_stroke.axhline(STROKE_LIMIT_M * 1e3, color="k", ls="--", lw=1,
                         label=f"stroke limit ({1e3 * STROKE_LIMIT_M:.0f} mm)")
        a_stroke.set_ylim(top=1.1 * max(np.nanmax(1e3 * h["stroke_m"]), 1e3 * STROKE_LIMIT_M))
        handles += a_stroke.get_legend_handles_labels()[0]
        if _any_mrea(result):
            limit_N = float(np.max(result.model.params.mr_max_force_N))
            a_force.axhline(limit_N * scale, color="0.45", ls="--", lw=1,
                            label=f"MR force limit ({format_force(limit_N, units)})")
            if np.nanmin(h["ea_force_N"]) < -0.25 * limit_N:
                a_force.axhline(-limit_N * scale, color="0.45", ls="--", lw=1)
            a_force.set_ylim(top=1.1 * max(np.nanmax(scale * h["ea_force_N"]), limit_N * scale))
            handles += a_force.get_legend_handles_labels()[0]
        floors = {}
        for i, r in enumerate(records):
            floors.setdefault(r["pulse"], i)
        styles = [("k", "-."), ("0.5", (0, (1, 1))), ("k", (0, (6, 2))), ("0.5", "-.")]
        for k, (pulse, i) in enumerate(floors.items()):
            colour, ls = styles[k % len(styles)]
            a_acc.plot(t_ms, h["floor_acc_mps2"][:, i] / G, color=colour, lw=1, ls=ls, label=f"floor, {pulse} pulse")
        handles += a_acc.get_legend_handles_labels()[0]
        a_lumbar.set_ylabel(f"lumbar load ({units})")
        a_stroke.set_ylabel("stroke (mm)")
        a_force.set_ylabel(f"absorber force ({units})")
        a_acc.set_ylabel("seat / floor acceleration (g)")
        for ax in axes[1]:
            ax.set_xlabel("time (ms)")
        fig.legend(handles=handles, loc="outside lower center", ncol=3)
        save_figure(fig, path, dpi)
        plt.close(fig)


def _validate(args) -> int:
    from crashseat_env.reports.validate import render_markdown, run_validation

    if args.json:
        check_output_path(args.json)
    report = run_validation(docs_dir=args.docs, quick=args.quick)
    if report["document"]:
        print(f"wrote {report['document']}")
    else:
        print(render_markdown(report))
    if args.json:
        atomic_write_text(args.json, json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


DEFAULT_EVAL_POLICIES = ("passive", "skyhook-paper", "skyhook-tuned", "soft-landing-feedback", "constant-ideal")


def _oracle_workers(policy, workers):
    """``policy`` with the oracle's bounds solved in ``workers`` processes where it is the oracle (None: its own)."""
    if workers is not None:
        from .baselines.oracle import Oracle

        if isinstance(policy, Oracle):
            policy.workers = int(workers)
    return policy


def _evaluate(args) -> int:
    # the outputs first: a path that is a file, or a folder that cannot be created, is refused before any work
    outputs = [(option, path) for option, path in (("--json", args.json), ("--csv", args.csv)) if path]
    for option, path in outputs:
        check_output_file(path, option, create_folder=True)
    if args.plots:
        check_creatable_folder(args.plots, "--plots")
    from .evaluation import evaluate as ev
    from .agents.registry import resolve_policy

    _check_plot_flags(args, "--plots", args.plots, ("plot_case", "format", "units", "dpi"))
    occupants = _split(args.occupants, "--occupants")
    pulses = _split(args.pulses, "--pulses")
    equipment = _floats(args.equipment, "--equipment")
    plot_case = _plot_case(args.plot_case, pulses, equipment)
    grid = ev.make_grid(occupants, pulses, equipment)       # its size is checked first
    # validate the grid (names, masses, pulses) before any policy runs
    make_params(occupant=occupants, pulse=[pulses[0]] * len(occupants))
    make_params(pulse=pulses, occupant=[occupants[0]] * len(pulses))
    make_params(equipment_kg=equipment, occupant=[occupants[0]] * len(equipment))
    specs = args.policy or list(DEFAULT_EVAL_POLICIES)
    from .agents.registry import is_path_spec

    load = {"stats": args.stats, "allow_pickle": args.allow_pickle, "observe": args.observe}
    if (args.stats or args.allow_pickle or args.observe) and not any(is_path_spec(s) for s in specs):
        raise ValueError("--stats, --allow-pickle and --observe apply to a model .zip given with --policy; none "
                         "was given")
    env_kwargs = {}
    if args.noise is not None:
        if not (np.isfinite(args.noise) and 0.0 <= args.noise <= 1.0):
            raise ValueError(f"--noise must be a standard deviation between 0 and 1 (scaled units), got {args.noise:g}")
        env_kwargs["sensor_noise_std"] = args.noise
    if args.lag is not None:
        if not (np.isfinite(args.lag) and 0.0 <= args.lag <= 1.0):
            raise ValueError(f"--lag must be an MR time constant between 0 and 1 s, got {args.lag:g}")
        env_kwargs["mr_lag_s"] = args.lag
    if args.oracle_workers is not None and args.oracle_workers < 1:
        raise ValueError(f"--oracle-workers must be a positive integer, got {args.oracle_workers}")
    if args.oracle_workers is not None and args.no_oracle:
        raise ValueError("--oracle-workers solves the oracle bound, which --no-oracle skips; give one of them")
    policies = unique_policy_names(specs, [_oracle_workers(resolve_policy(s, **load), args.oracle_workers)
                                           for s in specs])
    # every argument and policy is good: create the outputs' missing folders, before any simulation
    for option, path in outputs:
        make_output_file_folder(path, option)
    if args.plots:
        make_output_folder(args.plots, "--plots")
    results = {}
    for pol in policies:
        results[pol.name] = ev.run_policy(pol, grid, record=args.plots is not None, env_kwargs=env_kwargs or None)
    records = [r for res in results.values() for r in res["records"]]
    bound = {}
    if not args.no_oracle:
        oracle = results.get("oracle")
        if oracle is None:
            try:
                oracle = ev.run_policy(_oracle_workers(resolve_policy("oracle"), args.oracle_workers), grid,
                                       env_kwargs=env_kwargs or None)
            except ImportError:
                oracle = None
                print("note: the oracle bound is not available in this version; ratios to it are left blank")
        if oracle is not None:
            bound = {(r["occupant"], r["pulse"], r["equipment_kg"]): r["peak_lumbar_N"] for r in oracle["records"]}
    from .baselines.oracle import BOUND_TOLERANCE

    ev.attach_bound(records, bound, tolerance=BOUND_TOLERANCE)
    summary = ev.summarise(records)
    print(ev.format_table(records, summary))
    ident = None
    if args.json or args.csv:
        from crashseat_env.reports.provenance import identity

        keys = dict.fromkeys((r["occupant"], r["pulse"], r["equipment_kg"]) for r in records)
        ident = identity("evaluate", specs, scenarios=grid, env_kwargs=env_kwargs,
                         bounds={"grid": [bound[k] for k in keys if k in bound]} if bound else None)
        for pol, entry in zip(policies, ident["policies"]):
            entry["name"] = pol.name
    if args.json:
        atomic_write_text(args.json, ev.to_json(records, summary, ident))
        print(f"wrote {args.json}")
    if args.csv:
        atomic_write_text(args.csv, ev.to_csv(records, ident))
        print(f"wrote {args.csv}")
    if args.plots:
        case = None
        if plot_case is not None:  # the pulse as the records name it (a CSV path becomes its name)
            i = next(k for k, g in enumerate(grid) if g["pulse"] == plot_case[0])
            case = (next(iter(results.values()))["records"][i]["pulse"], plot_case[1])
        for path in ev.plot(results, args.plots, case=case, units=args.units or "kN", fmt=args.format or "png",
                            dpi=args.dpi):
            print(f"wrote {path}")
    return 0


def unique_policy_names(specs, policies):
    """Policies whose row names are distinct: a spec given twice is an error; two specs that load under one name
    (two model.zip files in different folders) are renamed to their specs, with a note."""
    seen = {}
    for spec in specs:
        if spec in seen:
            raise ValueError(f"--policy {spec!r} is given twice")
        seen[spec] = True
    names = [p.name for p in policies]
    for shared in dict.fromkeys(names):
        sharing = [i for i, name in enumerate(names) if name == shared]
        if len(sharing) > 1:
            print(f"note: policies {', '.join(specs[i] for i in sharing)} share the name {shared!r}; their rows "
                  "are named by their specs")
            for i in sharing:
                policies[i].name = specs[i]
    names = [p.name for p in policies]
    if len(set(names)) != len(names):
        raise ValueError(f"policies {', '.join(specs)} give rows of one name ({', '.join(names)}); pass each once")
    return policies


def _score(args) -> int:
    from .reports import score as sc

    if args.json:
        check_output_path(args.json)
    conditions = ("nominal", "robust") if args.condition == "both" else (args.condition,)
    payload = sc.score(args.policy, conditions=conditions, suites=args.suite or None)
    print(sc.format_score(payload))
    if args.json:
        atomic_write_text(args.json, json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _results(args) -> int:
    from crashseat_env.reports.results import write

    out = write(args.docs, args.policy)
    print(f"wrote {out['document']}" if out["document"] else out["markdown"])
    return 0


def _play(args) -> int:
    from .reports import watch

    watch.check_out(args.out)                # the output first, before any policy loads
    if not (np.isfinite(args.every_ms) and 1.0 <= args.every_ms <= 50.0):
        raise ValueError(f"--every-ms must be a number from 1 to 50 (ms between frames), got {args.every_ms:g}")
    if not (np.isfinite(args.slowdown) and 1.0 <= args.slowdown <= 1000.0):
        raise ValueError(f"--slowdown must be a number from 1 to 1000, got {args.slowdown:g}")
    make_params(occupant=args.occupant, pulse=args.pulse, equipment_kg=float(args.equipment))   # names, masses
    from .agents.registry import resolve_policy

    policy = resolve_policy(args.policy)
    scenario = {"occupant": args.occupant, "pulse": args.pulse, "equipment_kg": float(args.equipment)}
    r = watch.animate(policy, scenario, args.out, frame_every_s=args.every_ms / 1000.0, slowdown=args.slowdown)
    print(f"wrote {args.out}: {r['frames']} frames at {r['fps']:.1f} fps ({args.slowdown:g}x slower than real "
          f"time); {r['policy']} on {r['occupant']}, {r['pulse']}, {r['equipment_kg']:g} kg: peak lumbar "
          f"{r['peak_lumbar_N']:.0f} N = {r['lumbar_iarv_ratio']:.3f} of IARV, stroke {1000 * r['stroke_max_m']:.0f} "
          f"mm, end-stop {'HIT' if r['end_stop_hit'] else 'no'}")
    return 0


def _ride(args) -> int:
    from .reports import ride_results as rr

    if args.json:
        check_output_path(args.json)
    if isinstance(args.flight_systems, int) and not 1 <= args.flight_systems <= rr.MAX_FLIGHT_SYSTEMS:
        raise ValueError(f"--flight-systems must be an integer from 1 to {rr.MAX_FLIGHT_SYSTEMS} (10^5 flight "
                         f"seconds, about 6.5 GB), got {args.flight_systems}")
    specs = args.policy or list(rr.RIDE_CONTROLLERS)
    for spec in specs:
        rr.resolve(spec)                      # an unknown controller fails before any run
    if "ride-passive" not in specs:           # the ride reference the targets are measured against
        specs = ["ride-passive", *specs]
    data = rr.measure(specs, flight_systems=args.flight_systems, sweep=False)
    print(rr.format_report(data))
    if args.json:
        atomic_write_text(args.json, rr.to_json(data) + "\n")
        print(f"wrote {args.json}")
    return 0


def _soak(args) -> int:
    from .bench import soak

    argv = ["--episodes", str(args.episodes), "--num-envs", str(args.num_envs)]
    argv += ["--json", args.json] if args.json else []
    argv += ["--docs", args.docs] if args.docs else []
    return soak.main(argv)


def _reproduce(args) -> int:
    from crashseat_env.reports.reproduce import run

    out = run(args.docs)
    if out["document"] is None:
        print(out["markdown"])
    print(f"{'wrote ' + out['document'] if out['document'] else 'no document written (pass --docs DIR)'} "
          f"({len(out['results'])} controllers"
          + (f"; not available: {', '.join(out['missing'])}" if out["missing"] else "") + ")")
    return 0


def _bench(args) -> int:
    from .bench import environment, simulator, startup

    if args.json:
        check_output_path(args.json)
    docs = ["--docs", args.docs] if args.docs else []
    rc = 0
    if args.only in (None, "sim"):
        rc = simulator.main((["--quick"] if args.quick else []) + docs)
    if args.only in (None, "env"):
        env_argv = (["--sizes", "1", "64", "--min-time", "0.3", "--quick"] if args.quick else [])
        env_argv += ["--json", args.json] if args.json else []
        rc = rc or environment.main(env_argv + docs)
    if args.only in (None, "kernel"):
        from .bench import kernel         # imports Numba: only when the kernel's benchmark runs
        rc = rc or kernel.main((["--quick"] if args.quick else []) + docs)
    if args.only in (None, "oracle"):
        from .bench import oracle         # imports the baselines: only when the oracle's benchmark runs
        rc = rc or oracle.main((["--quick"] if args.quick else []) + docs)
    if args.only in (None, "startup"):
        rc = rc or startup.main((["--quick"] if args.quick else []) + docs)
    return rc


def _train(args) -> int:
    from .agents.arguments import parse_args

    parse_args(args.args, prog="crashseat train")    # --help and bad flags answer here, before SB3 and torch load
    from .agents.train import run_command

    return run_command(args.args)


def _sweep(args) -> int:
    from .sweep import main_args

    return main_args(args)


#: The top-level help's description (plain text: argparse prints it as it is).
DESCRIPTION = ("Simulate a helicopter crash seat with a magnetorheological energy absorber, compare and score "
               "controllers of the absorber, and regenerate the project's reports.")
EPILOG = "Run 'crashseat COMMAND --help' for the options of one command."
#: Each command's line in the top-level help, and its description in its own help.
COMMAND_HELP = {
    "simulate": "Run crash simulations with a passive or constant-force absorber and print the injury table.",
    "score": "Score a policy on the versioned benchmark suites against the oracle bound and the yardsticks.",
    "results": "Regenerate docs/RESULTS.md, which measures a learned policy against the training targets.",
    "ride": "Measure ride controllers on the ride-and-crash task (CrashSeatRide-v1): ride comfort in flight, "
            "crash protection, false alarms and response latency.",
    "validate": "Regenerate docs/VALIDATION.md and its figures, the checks of the model.",
    "evaluate": "Compare controllers across occupants, crash pulses and equipment masses.",
    "play": "Watch one crash under a controller: write an animated GIF (or MP4) of the seat and occupant, with "
            "the absorber force, lumbar load and stroke traced beneath.",
    "soak": "Play a million randomised episodes and check for non-finite states, episodes that never end and "
            "memory growth (docs/RELIABILITY.md).",
    "reproduce": "Regenerate docs/REPRODUCTION.md, the report's figures 9 to 11 beside this simulator's.",
    "bench": "Measure the speed of the simulator, the environment, the compiled kernel and this command's "
             "startup, and regenerate docs/BENCHMARKS.md.",
    # the first line of crashseat_env.agents.train's docstring, the description of its own --help
    "train": "Train a crash-seat MREA controller with Stable-Baselines3, then compare it with the baselines.",
    "sweep": "Run a sweep of training runs (grids, seeds, searches) on Ray Tune; it needs "
             "pip install \".[sweep]\".",
}

DOCS_HELP = ("docs folder for {doc} (default: the checkout's docs/ for a full run from a source checkout; "
             "from an installed package, or for a --quick run, nothing is written unless this is given)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="crashseat", description=DESCRIPTION, epilog=EPILOG)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", title="commands")

    def command(name):
        return sub.add_parser(name, help=COMMAND_HELP[name], description=COMMAND_HELP[name])

    sp = command("simulate")
    sp.add_argument("--occupant", default="50M",
                    help=f"comma list of presets ({', '.join(PRESET_NAMES)}) or total masses in kg (40-130)")
    sp.add_argument("--pulse", default="paper", help=f"comma list of {', '.join(NAMED_PULSES)} or CSV paths")
    sp.add_argument("--absorber", default="passive", choices=ABSORBER_NAMES)
    sp.add_argument("--force", type=float, default=None, help="constant MREA force command, N (with --absorber mrea)")
    sp.add_argument("--equipment", default="0", help="comma list of body-worn equipment masses, kg")
    sp.add_argument("--equipment-on", default="thorax", choices=EQUIPMENT_PLACES,
                    help="where the equipment mass rides: 'thorax' (a vest, the worse case for the lumbar load) or "
                         "'seat' (the report's section 10 sled case, 'added to the seat')")
    sp.add_argument("--leg", default="coupled", choices=LEG_NAMES)
    sp.add_argument("--element-scaling", dest="element_scaling", default="report", choices=tuple(ELEMENT_SCALINGS),
                    help="how the body elements follow the occupant's mass: report (Table 2 for every size, the "
                         "default), mass (stiffness and damping times mass / 50M's) or mertz (their cube root and "
                         "two-thirds power; docs/MODEL.md section 3)")
    sp.add_argument("--dt", type=float, default=1e-3, help="control step, s")
    sp.add_argument("--horizon", type=float, default=0.25, help="simulated time, s")
    sp.add_argument("--json", help="write the results as JSON to this file")
    sp.add_argument("--plot", help="write time-history plots to this file; its suffix (.png, .pdf, .svg) sets the "
                                   "format")
    sp.add_argument("--units", choices=("kN", "lbf"), help="unit of the forces on the plot (default kN; the table "
                                                           "stays in N, with an lbf column)")
    sp.add_argument("--dpi", type=float, help=f"resolution of a PNG plot (default {DEFAULT_DPI})")
    sp.set_defaults(func=_simulate)
    sc = command("score")
    sc.add_argument("policy", help="a policy name, a model .zip, or file.py:function / module:function")
    sc.add_argument("--condition", choices=("nominal", "robust", "both"), default="both",
                    help="nominal, robust (sensor noise and MR lag, crashseat_env.evaluation.suites) or both (default)")
    sc.add_argument("--suite", action="append", choices=("default", "held-out"),
                    help="score on this suite only (repeatable; default: every suite)")
    sc.add_argument("--json", help="write the score as JSON (with the suite, env and package versions)")
    sc.set_defaults(func=_score)
    rs = command("results")
    rs.add_argument("--policy", default="pretrained", help="policy to measure (default: the shipped pretrained one)")
    rs.add_argument("--docs", help=DOCS_HELP.format(doc="RESULTS.md"))
    rs.set_defaults(func=_results)
    rd = command("ride")
    rd.add_argument("--policy", action="append",
                    help="a ride controller (repeatable): ride-passive, ride-flea, ride-skyhook, ride-switched, "
                         "ride-crash-switched (optionally +CRASH, e.g. ride-crash-switched+pretrained), the shipped "
                         "learned pretrained-ride, a model .zip trained by train.py --task ride-crash, or "
                         "file.py:name; default: the RESULTS set")
    rd.add_argument("--flight-systems", type=int, default=1053,
                    help="flight segments of 10 s without a crash for the ride figures and false alarms "
                         "(default 1053: about 10^4 flight seconds; at most 10000)")
    rd.add_argument("--json", help="write every figure as JSON")
    rd.set_defaults(func=_ride)
    vp = command("validate")
    vp.add_argument("--json", help="also write the figures as JSON")
    vp.add_argument("--docs", help=DOCS_HELP.format(doc="VALIDATION.md and figures/"))
    vp.add_argument("--quick", action="store_true", help="fewer cases (for tests); does not meet the full report")
    vp.set_defaults(func=_validate)
    ep = command("evaluate")
    ep.add_argument("--policy", action="append",
                    help="baseline or shipped policy name, your controller (file.py:name or module:name), "
                         "or an SB3 .zip path; repeat for several (default: "
                         + ", ".join(DEFAULT_EVAL_POLICIES) + ")")
    ep.add_argument("--occupants", default="5F,50M,95M", help="comma list of presets or masses in kg")
    ep.add_argument("--pulses", default="paper,sled,severe,far27", help="comma list of pulse names or CSV paths")
    ep.add_argument("--equipment", default="0,20", help="comma list of equipment masses, kg")
    ep.add_argument("--json", help="write results as JSON to this file (its missing folders are created)")
    ep.add_argument("--csv", help="write results as CSV to this file (its missing folders are created)")
    ep.add_argument("--plots", help="folder for the time-history and summary plots (created if missing)")
    ep.add_argument("--stats", help="normalisation statistics (<stem>.obs_stats.json) for the --policy model .zip, "
                                    "instead of the ones its manifest names")
    ep.add_argument("--allow-pickle", action="store_true",
                    help="read an old vecnormalize.pkl beside a model (it runs pickle: only for files you trust)")
    ep.add_argument("--observe", choices=("basic", "stopping", "full"),
                    help="observation mode of a --policy model .zip saved without a manifest (one with a manifest "
                         "uses its own)")
    ep.add_argument("--noise", type=float, help="sensor noise standard deviation, scaled units (e.g. 0.01)")
    ep.add_argument("--lag", type=float, help="MR yield-force time constant in s (e.g. 0.01)")
    ep.add_argument("--plot-case", metavar="PULSE[,EQUIPMENT]",
                    help="the (pulse, equipment kg) case of the per-occupant time plots, from the grid (default: "
                         "the first pulse and equipment, e.g. paper,0)")
    ep.add_argument("--format", choices=("png", "pdf", "svg"), help="file format of the plots (default png)")
    ep.add_argument("--units", choices=("kN", "lbf"), help="unit of the forces on the plots (default kN; the "
                                                           "tables and JSON stay in N)")
    ep.add_argument("--dpi", type=float, help=f"resolution of PNG plots (default {DEFAULT_DPI})")
    ep.add_argument("--no-oracle", action="store_true", help="skip the oracle bound (no ratio to it)")
    ep.add_argument("--oracle-workers", type=int, metavar="N",
                    help="processes that solve the oracle bounds missing from the cache (default 1; the bounds do "
                         "not depend on it)")
    ep.set_defaults(func=_evaluate)
    sp2 = command("soak")
    sp2.add_argument("--episodes", type=int, default=1_000_000, help="episodes to play (at most 10^9)")
    sp2.add_argument("--num-envs", type=int, default=4096, help="systems in the batch (at most 2^20)")
    sp2.add_argument("--json", help="write the figures as JSON")
    sp2.add_argument("--docs", help=DOCS_HELP.format(doc="RELIABILITY.md's soak section"))
    sp2.set_defaults(func=_soak)
    rp = command("reproduce")
    rp.add_argument("--docs", help=DOCS_HELP.format(doc="REPRODUCTION.md and figures/reproduction/"))
    rp.set_defaults(func=_reproduce)
    bp = command("bench")
    bp.add_argument("--json", help="write the environment benchmark results as JSON")
    bp.add_argument("--only", choices=("sim", "env", "kernel", "oracle", "startup"),
                    help="run only one of the benchmarks: the simulator, the environment, the compiled kernel "
                         "against the NumPy step, the oracle bound's solve, or the start-up time of this command")
    bp.add_argument("--quick", action="store_true", help="small sizes, short timing (a smoke run: writes no "
                                                          "document unless --docs is given)")
    bp.add_argument("--docs", help=DOCS_HELP.format(doc="BENCHMARKS.md and figures/batch_scaling.png"))
    bp.set_defaults(func=_bench)
    # every option is train.py's own (crashseat_env.agents.arguments parses them, --help included)
    tp = sub.add_parser("train", help=COMMAND_HELP["train"], description=COMMAND_HELP["train"], add_help=False,
                        prefix_chars="\0")
    tp.add_argument("args", nargs=argparse.REMAINDER)
    tp.set_defaults(func=_train)

    wp = command("sweep")
    wp.add_argument("spec", help="the sweep's spec file (TOML: name, seeds, [base], [grid], [search])")
    wp.add_argument("--out", default="sweeps", help="parent folder of the sweep's folder (default: sweeps)")
    wp.add_argument("--address", help="join this running Ray cluster ('auto', or the head's host:port) instead "
                                      "of starting a local Ray on this machine's cores")
    wp.add_argument("--max-concurrent", type=int, help="at most this many trials at once (default: one per CPU; "
                                                                  "at most 1024)")
    wp.add_argument("--resume", action="store_true", help="continue the interrupted sweep; finished trials are "
                                                          "not run again")
    wp.add_argument("--train", help="a train.py file to run instead of the installed training code "
                                    "(crashseat_env.agents.train, what python train.py and crashseat train run)")
    wp.set_defaults(func=_sweep)
    pp = command("play")
    pp.add_argument("--policy", default="pretrained", help="baseline or shipped policy name, your controller "
                    "(file.py:name or module:name), or an SB3 .zip path (default: pretrained)")
    pp.add_argument("--occupant", default="50M", help=f"a preset ({', '.join(PRESET_NAMES)}) or a total mass in kg")
    pp.add_argument("--pulse", default="paper", help=f"one of {', '.join(NAMED_PULSES)} or a CSV path")
    pp.add_argument("--equipment", type=float, default=0.0, help="body-worn equipment mass, kg")
    pp.add_argument("--out", required=True, help="the animation to write: .gif, or .mp4 with ffmpeg on the PATH")
    pp.add_argument("--every-ms", type=float, default=5.0, help="simulated milliseconds between frames (default 5)")
    # numpy only: the drawing is imported when a frame is drawn
    from crashseat_env.reports.watch import DEFAULT_SLOWDOWN

    pp.add_argument("--slowdown", type=float, default=DEFAULT_SLOWDOWN,
                    help="playback this many times slower than real time (default %(default)g)")
    pp.set_defaults(func=_play)
    return ap



def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FloatingPointError) as exc:
        # NonFiniteStateError (a FloatingPointError) is the simulator's; importing it here would load SciPy
        # for every command, and it can only have been raised when crashseat_env.physics.dynamics was imported
        dyn = sys.modules.get(f"{__package__}.physics.dynamics")
        if not isinstance(exc, ValueError) and not (dyn is not None and isinstance(exc, dyn.NonFiniteStateError)):
            raise
        print(f"crashseat {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
