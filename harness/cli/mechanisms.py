"""`harness mechanisms`: the registered mechanisms, and what each supports."""

from __future__ import annotations

import json
import sys

from ..forms import reduced_models
from ..mechanisms import get_mechanism, mechanism_names

__all__ = ["add_parser", "run", "list_mechanisms"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("mechanisms", help="list the mechanisms (--mechanism NAME)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def list_mechanisms(as_json: bool) -> int:
    rows = []
    for name in mechanism_names():
        m = get_mechanism(name)
        rows.append({"name": m.name, "title": m.title,
                     "coordinates": [c.name for c in m.coordinates],
                     "presets": sorted(m.model.presets), "default_preset": m.model.default_preset,
                     "closed_loop": m.closed_loop, "designed_controller": m.control is not None,
                     "mjcf": m.has_mujoco, "inputs": list(m.inputs),
                     "actuator_states": [a.name for a in m.actuator_states],
                     "models": ["mujoco", *reduced_models(m)],
                     "plants": list(m.plant_setups),
                     # One pipeline serves every mechanism (the key stays for earlier readers).
                     "pipeline": "generic"})
    if as_json:
        json.dump({"mechanisms": rows}, sys.stdout)
        sys.stdout.write("\n")
    else:
        for r in rows:
            print(f"{r['name']:<10} {r['title']}")
            print(f"{'':<10} coordinates: {', '.join(r['coordinates'])}; inputs: "
                  f"{', '.join(r['inputs']) or 'none'}; presets: {', '.join(r['presets'])}; "
                  f"{'closed loop' if r['closed_loop'] else 'open loop'}")
    return 0


def run(args, mechanism) -> int:
    return list_mechanisms(args.json)
