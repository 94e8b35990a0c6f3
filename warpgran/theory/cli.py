"""``warpgran theory`` command line.

    warpgran theory [--modes N] [--json]
        Table I: kappa_n, T_n/T1, b^a_n/b*, b^d_n/b* for the first N modes (default 3).
    warpgran theory t1 --h H --d D --theta DEG --s S --beta B [--g G] [--json]
        T1 [s] of Eq. (13).

Bad input prints one line on stderr naming the parameter and exits with status 2.
The main CLI calls :func:`register` on its subparsers and then ``args.func(args)``;
:func:`main` builds a stand-alone parser (``python -m warpgran.theory.cli theory --json``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .solution import FlowParams, t1_prefactor, table_one, time_constants

__all__ = ["register", "main"]


def _one_line_error(parser: argparse.ArgumentParser):
    def error(message):  # replaces argparse's usage + message (several lines) by one line
        sys.stderr.write(f"{parser.prog}: error: {message}\n")
        sys.exit(2)
    return error


def _cmd_table(args) -> int:
    n = args.modes
    if n < 1:
        print(f"warpgran theory: error: --modes must be >= 1; got --modes={n}", file=sys.stderr)
        return 2
    tab = table_one(n)
    rows = [{"n": i + 1, "kappa": float(tab["kappa"][i]), "T_over_T1": float(tab["T_ratio"][i]),
             "b_a_over_b_star": float(tab["b_a"][i]), "b_d_over_b_star": float(tab["b_d"][i])}
            for i in range(n)]
    if args.json:
        print(json.dumps({"t1_prefactor": t1_prefactor(), "modes": rows}))
    else:
        print("Table I (Parez, Aharonov & Toussaint 2016): kappa_n = zeros of J_{-1/3};"
              f" T1 = {t1_prefactor():.4f} sqrt(s) h^1.5/(beta d sqrt(g cos theta))")
        print(f"{'n':>3} {'kappa_n':>10} {'T_n/T1':>10} {'b^a_n/b*':>10} {'b^d_n/b*':>10}")
        for r in rows:
            print(f"{r['n']:>3d} {r['kappa']:>10.4f} {r['T_over_T1']:>10.4f} "
                  f"{r['b_a_over_b_star']:>10.4f} {r['b_d_over_b_star']:>10.4f}")
    return 0


def _cmd_t1(args) -> int:
    try:
        # theta_r does not enter T1; any admissible value is used to build FlowParams.
        p = FlowParams.from_degrees(h=args.h, d=args.d, theta=args.theta, theta_r=45.0,
                                    beta=args.beta, s=args.s, g=args.g)
    except ValueError as e:
        print(f"warpgran theory t1: error: --{e}", file=sys.stderr)  # e starts with the name
        return 2
    T1 = float(time_constants(p, 1)[0])
    if args.t1_json or getattr(args, "json", False):  # --json before or after 't1'
        print(json.dumps({"T1_s": T1, "h": p.h, "d": p.d, "theta_deg": math.degrees(p.theta),
                          "s": p.s, "beta": p.beta, "g": p.g}))
    else:
        print(f"T1 = {T1:.6g} s")
    return 0


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``theory`` subcommand (and its ``t1`` subcommand) to an argparse subparsers
    object; ``args.func(args)`` then runs it and returns the exit status."""
    p = subparsers.add_parser("theory", help="analytic solution of Parez et al. (2016)",
                              description="Print Table I of Parez, Aharonov & Toussaint (2016).")
    p.error = _one_line_error(p)
    p.add_argument("--modes", type=int, default=3, help="number of modes (default 3)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_table)
    sub = p.add_subparsers(dest="theory_command")
    q = sub.add_parser("t1", help="T1 [s] of Eq. (13)",
                       description="Print the transient time T1 [s] of Eq. (13).")
    q.error = _one_line_error(q)
    q.add_argument("--h", type=float, required=True, help="flow thickness [m]")
    q.add_argument("--d", type=float, required=True, help="grain size [m]")
    q.add_argument("--theta", type=float, required=True, help="slope angle [deg]")
    q.add_argument("--s", type=float, required=True, help="solid fraction")
    q.add_argument("--beta", type=float, required=True, help="mu(I) slope beta")
    q.add_argument("--g", type=float, default=9.81, help="gravity [m/s^2] (default 9.81)")
    q.add_argument("--json", dest="t1_json", action="store_true", help="print JSON")
    q.set_defaults(func=_cmd_t1)
    return p


def main(argv=None) -> int:
    """Stand-alone entry point with only the ``theory`` subcommand."""
    parser = argparse.ArgumentParser(prog="warpgran")
    parser.error = _one_line_error(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
