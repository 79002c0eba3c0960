"""Quick optimizer run: ``python -m mavplan.optimize SCENARIO [--scheme S] [--radius-scale X] [--no-angle] [-o solution.json]``.

Prints one line per BCD iteration and a summary; ``mavplan plan`` is the full
command (checker, missions, figures).  Exit 2 on bad input, 1 if planning fails.
"""

from __future__ import annotations

import argparse
import sys

from mavplan.errors import InputError, JobError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mavplan.optimize", description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--scheme", default="joint", choices=["joint", "no-opt", "only-traj"])
    parser.add_argument("--radius-scale", type=float, default=None)
    parser.add_argument("--no-angle", action="store_true")
    parser.add_argument("-o", "--output", default=None, help="write solution.json here")
    args = parser.parse_args(argv)
    from mavplan.optimize import optimize
    from mavplan.scenario import load_scenario
    from mavplan.solution import write_solution

    try:
        scenario = load_scenario(args.scenario)
        if args.radius_scale is not None:
            scenario = scenario.with_radius_scale(args.radius_scale)
        if args.no_angle:
            scenario = scenario.without_angle_limits()

        def progress(record):
            change = "" if record.relative_change is None else f"  change {record.relative_change:+.2e}"
            print(f"{record.start:<9.9} iteration {record.iteration:3d}  {record.throughput_bits_per_hz:10.4f} bit/Hz{change}  "
                  f"SCA steps {record.sca_steps:2d}  {record.seconds:7.2f} s", flush=True)

        solution = optimize(scenario, args.scheme, on_iteration=progress)
    except InputError as exc:
        print(exc.render(), file=sys.stderr)
        return 2
    except JobError as exc:
        print(f"failed: {exc}", file=sys.stderr)
        return 1
    solver = solution.solver
    print(f"{scenario.name} {args.scheme}: {solution.throughput_bits_per_hz:.4f} bit/Hz, converged={solution.converged}, "
          f"{len(solution.history) - 1} iterations, {solver['solves']} solves, wall {solver['wall_seconds']:.2f} s, "
          f"solver {solver['seconds']:.2f} s, statuses {solver['statuses']}")
    for note in solution.notes:
        print(f"note: {note}")
    if args.output:
        write_solution(solution, args.output)
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
