"""``ufcmt fmu ...``: registered into the ``ufcmt`` command through the entry point
group ``ufcmt.commands`` (so that ``mstmm`` does not import this package)."""

from __future__ import annotations

def _cmd_build(args):
    from fmu_src.build import build_fmu
    from mstmm.cli import json_document
    res = build_fmu(args.model, args.output, tunables=args.tunable or (), fmax_hz=args.fmax,
                    crosscheck=not args.no_crosscheck)
    doc = {"fmu": str(res.fmu), "model_identifier": res.model_identifier, "guid": res.guid,
           "n_modes": res.n_modes, "fmax_hz": res.fmax_hz, "tunables": res.tunables,
           "crosscheck": res.crosscheck, "elapsed_s": res.elapsed_s,
           "units": {"fmax_hz": "Hz", "elapsed_s": "s"}}
    if args.json:
        print(json_document(doc))
    else:
        print(f"wrote {res.fmu} ({res.model_identifier}, {res.n_modes} modes <= "
              f"{res.fmax_hz:g} Hz, tunable: {', '.join(res.tunables) or 'none'}, "
              f"{res.elapsed_s:.1f} s)")
        for k, v in res.crosscheck.items():
            print(f"  cross-check {k}: {v}")
    return 0


def register(subparsers):
    """Add ``fmu`` and its subcommands to the ``ufcmt`` parser."""
    p = subparsers.add_parser("fmu", help="FMI 2.0 co-simulation FMU of a model")
    sub = p.add_subparsers(dest="fmu_command", required=True)
    b = sub.add_parser("build", help="build the FMU (default: the bundled UFCMT)")
    b.add_argument("--model", help="model TOML file with [[input]]/[[output]] tables "
                                   "(default: the bundled UFCMT)")
    b.add_argument("-o", "--output", help="FMU file or directory (default dist/<model>.fmu)")
    b.add_argument("--tunable", action="append", metavar="ELEMENT.FIELD",
                   help="structural parameter exposed as an FMU parameter, e.g. 30.k_z "
                        "(repeatable); a change re-solves the eigenproblem at initialisation")
    b.add_argument("--fmax", type=float, default=2000.0,
                   help="cut-off of the retained modes [Hz] (default 2000)")
    b.add_argument("--no-crosscheck", action="store_true",
                   help="do not write the FMI Cross-Check files beside the FMU")
    b.add_argument("--json", action="store_true", help="print one JSON document")
    b.set_defaults(func=_cmd_build)
