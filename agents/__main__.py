"""``python -m crashseat_env.agents convert-pickle PKL [OUT]`` and ``... seal MODEL``: bring an old model up to date.

This module owns those two commands.  ``convert-pickle`` writes the plain statistics file
``<stem>.obs_stats.json`` that the loaders read instead of a model's old ``vecnormalize.pkl``, and records it in
the model's manifest (:mod:`crashseat_env.agents.pipeline`); it unpickles ``PKL``, once: run it only on files you
trust.  ``seal`` adds the digest of its settings (``settings_sha256``) to a manifest saved before manifests
carried one, after checking its files (:func:`crashseat_env.agents.pipeline.seal_manifest`).
"""
from __future__ import annotations

import argparse
import sys

from .pipeline import convert_vecnormalize_pickle, seal_manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.agents", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    cp = sub.add_parser("convert-pickle", help="write <stem>.obs_stats.json from <stem>.vecnormalize.pkl "
                                                "(unpickles it: only for files you trust)")
    cp.add_argument("pkl", help="the old statistics, <stem>.vecnormalize.pkl (or vecnormalize.pkl with OUT)")
    cp.add_argument("out", nargs="?", help="default: <stem>.obs_stats.json beside the pickle")
    sp = sub.add_parser("seal", help="add settings_sha256 to the manifest of a model saved before manifests "
                                     "carried it (its files must match the manifest)")
    sp.add_argument("model", help="the model's .zip; its manifest <stem>.crashseat.json is rewritten")
    args = ap.parse_args(argv)
    try:
        out = seal_manifest(args.model) if args.command == "seal" else convert_vecnormalize_pickle(args.pkl, args.out)
    except ValueError as exc:
        print(f"python -m crashseat_env.agents: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
