#!/usr/bin/env python3
"""The histogram vs particle filter study of docs/particle-filter.md.

Takes the methods of a finished `loci demo` (its summary.json records every method's resolved
configuration), reruns chosen methods on the same map and paths with the particle filter at
several particle counts, and prints one Markdown table (EDC100, EDC50, final error as mean ±
1.96·SEM, wall time and ms per step) with the demo's histogram runs beside them.

    cargo build --release
    target/release/loci demo                         # out/demo: map, paths, histogram runs
    python3 scripts/particle-study.py [--demo out/demo] [--methods loci,loci-landmarks-only] \
        [--particles 10000,100000,1000000] [--loci target/release/loci] [-o out/particle-study]
"""
import argparse
import json
import os
import subprocess
import sys


def fmt(m):
    ci = m.get("ci95")
    return f"{m['mean']:.1f} ± {ci:.1f}" if ci is not None else f"{m['mean']:.1f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demo", default="out/demo")
    ap.add_argument("--methods", default="loci,loci-landmarks-only")
    ap.add_argument("--particles", default="10000,100000,1000000")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loci", default="target/release/loci")
    ap.add_argument("-o", "--output", default="out/particle-study")
    a = ap.parse_args()
    demo = json.load(open(os.path.join(a.demo, "summary.json")))
    experiments = demo["config"]["experiments"]
    os.makedirs(a.output, exist_ok=True)
    rows = []
    for method in a.methods.split(","):
        if method not in experiments:
            sys.exit(f"{a.demo}/summary.json has no method {method!r} (has {', '.join(experiments)})")
        base = experiments[method]
        runs = [("histogram", os.path.join(a.demo, method), None)]
        for n in [int(x) for x in a.particles.split(",")]:
            cfg = json.loads(json.dumps(base))
            cfg["name"] = f"{method}-particles-{n}"
            cfg["output"] = os.path.join(a.output, f"{method}-particles-{n}")
            cfg["filter"] = {"type": "particle", "options": {"particles": n, "seed": a.seed}}
            path = os.path.join(a.output, f"{method}-particles-{n}.json")
            with open(path, "w") as f:
                json.dump(cfg, f, indent=2)
            if not os.path.exists(os.path.join(cfg["output"], "summary.json")):
                print(f"running {cfg['name']}", file=sys.stderr, flush=True)
                subprocess.run([a.loci, "run", path], check=True)
            runs.append((f"particle N={n:,}", cfg["output"], n))
        for label, out, n in runs:
            s = json.load(open(os.path.join(out, "summary.json")))
            timing_path = os.path.join(out, "timing.json")
            if os.path.exists(timing_path):
                t = json.load(open(timing_path))
                seconds, steps = t["seconds"], t["steps"]
            else:
                seconds = demo["methods"][method]["seconds"]
                steps = s["config"]["steps"]
            rows.append((method, label, s, seconds, steps))
    threads = os.cpu_count()
    print(f"| method | filter | EDC₁₀₀ (m) | EDC₅₀ (m) | final error (m) | wall (s) | ms per step |")
    print("|---|---|---|---|---|---|---|")
    for method, label, s, seconds, steps in rows:
        # Paths run in parallel, one per core: a step of one path costs wall × cores / steps.
        ms = 1000.0 * seconds * threads / steps
        print(f"| {method} | {label} | {fmt(s['edc_100_m'])} | {fmt(s['edc_50_m'])} | {fmt(s['final_error_m'])} | {seconds:.0f} | {ms:.1f} |")


if __name__ == "__main__":
    main()
