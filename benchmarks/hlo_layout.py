"""The compiled step of propagate_batch on the roofline case, per carry layout (issue #12).

For each layout (``vmap``: a (batch, 13) state; ``batch-major``: (13, batch) rows) this
compiles the batched program on one CPU device and reads its optimized HLO
(``jax.jit(...).lower(...).compile().as_text()``): for the innermost while loop (the step)
it prints the fusions and other instructions its body calls, the instructions inside those
fusions, the transposes and copies, and the shapes with layouts of the loop's carry (does a
(13, batch) carry stay ``{1,0}``, i.e. each component a contiguous row, or did XLA's layout
assignment transpose it?).

    python benchmarks/hlo_layout.py [--batch 1024] [--dump DIR]
"""

from __future__ import annotations

import argparse
import collections
import re
from pathlib import Path

import jax

import sixdof_jax as sj
from sixdof_jax.batch import sharded

from bench_roofline import roofline_states  # same folder


def computations(text):
    """{name: [instruction lines]} of an HLO module's text."""
    comps, name = {}, None
    for line in text.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m and not line.startswith(" "):
            name = m.group(1)
            comps[name] = [line]
        elif name is not None:
            comps[name].append(line)
            if line == "}":
                name = None
    return comps


def step_body(comps):
    """The body of the innermost while loop: one that calls no other while."""
    bodies = [m.group(1) for lines in comps.values() for ln in lines
              for m in [re.search(r"body=%?([\w.\-]+)", ln)] if m]
    inner = [b for b in bodies if not any(" while(" in ln for ln in comps[b])]
    return inner[0] if inner else bodies[-1]


def report(text, batch):
    comps = computations(text)
    body = step_body(comps)
    lines = comps[body]
    ops = collections.Counter()
    fused = 0
    for ln in lines[1:]:
        m = re.search(r"= \S+ ([\w\-]+)\(", ln)
        if not m:
            continue
        ops[m.group(1)] += 1
        c = re.search(r"calls=%?([\w.\-]+)", ln)
        if m.group(1) == "fusion" and c:
            fused += len([x for x in comps.get(c.group(1), [])[1:] if " = " in x])
    # shapes with layouts of the state-sized arrays in the body and in the fusions it calls
    # (f64[N,13]{1,0}: trajectory-major; f64[13,N]{1,0}: each component a contiguous row)
    called = [c for ln in lines for c in re.findall(r"calls=%?([\w.\-]+)", ln)]
    text_all = "\n".join(lines + [x for c in called for x in comps.get(c, [])])
    shapes = collections.Counter(re.findall(rf"f64\[(?:{batch},13|13,{batch})\]\{{[\d,]*\}}",
                                            text_all))
    print(f"  step body {body}: {ops['fusion']} fusions, {fused} fused instructions, "
          f"{ops['transpose']} transposes, {ops['copy']} copies, other: "
          + ", ".join(f"{k} {v}" for k, v in sorted(ops.items())
                      if k not in ("fusion", "transpose", "copy", "parameter",
                                   "get-tuple-element", "tuple", "constant")))
    print("  (batch, 13)-sized arrays in the step and its fusions: "
          + ", ".join(f"{k} x{v}" for k, v in shapes.most_common()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--dump", type=Path, default=None, help="write each optimized HLO here")
    args = ap.parse_args(argv)
    case = sj.load_case("roofline")
    x0 = roofline_states(args.batch)
    import batch_major

    static = dict(n_steps=args.steps, save_every=args.steps, scheme=case.scheme,
                  freeze="coefficients", ground_stop=False,
                  mass_structure=case.model.vehicle.mass_structure(), unroll=1)
    progs = {
        "vmap": lambda: sharded._compiled(
            jax.tree.structure(case.model), (None,) * len(jax.tree.leaves(case.model)),
            jax.tree.structure(x0), (0,) * len(jax.tree.leaves(x0)),
            tuple(sorted({"n_steps": args.steps, "save_every": args.steps,
                          "scheme": case.scheme,
                          "_mass_structure": static["mass_structure"],
                          "_rolled_stages": False}.items())),  # as propagate_batch
            tuple(jax.devices()[:1])).lower(case.model, x0, {"dt": case.dt,
                                                             "stop_alt_m": None}),
        "batch-major": lambda: batch_major._program(
            tuple(jax.devices()[:1]), tuple(sorted(static.items()))).lower(
                case.model, x0, case.dt, 0.0, None, 0.0),
    }
    for layout, lower in progs.items():
        text = lower().compile().as_text()
        print(f"{layout} (batch {args.batch}):")
        report(text, args.batch)
        if args.dump:
            args.dump.mkdir(parents=True, exist_ok=True)
            (args.dump / f"{layout}.hlo.txt").write_text(text)


if __name__ == "__main__":
    main()
