#!/usr/bin/env python3
"""Published figures, generated: result summaries in docs/results/ and the tables made from them.

    python3 scripts/results.py collect OUT_DIR NAME --command "loci demo …" [--commit C] [-o FILE]
        Reads a `loci demo` output folder (OUT_DIR/summary.json, OUT_DIR/compare/paired.csv)
        and writes the compact result summary docs/results/NAME.json (or FILE; `-` for stdout):
        per method its EDC100, EDC50 and final error (mean and 1.96·SEM), the paired difference
        from `loci` (mean, 1.96·SEM, paths where the method is lower), where its observations
        came from, plus the command and commit that produced it.
    python3 scripts/results.py render [--check]
        Rewrites every table block of README.md and docs/*.md from the summaries:
        `<!-- results:NAME -->` … `<!-- /results:NAME -->`. With --check, writes nothing and
        exits 1 naming each block that differs from its summary (CI runs this).

Numbers are printed with one decimal, as `loci compare` and the demo print them.
"""

import argparse
import csv
import json
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "docs", "results")
# The method the paired differences are taken against: the first of these the demo ran.
REFERENCES = ["loci", "loci-landmarks-only"]
METRICS = ["edc_100_m", "edc_50_m", "final_error_m"]
# The demo's method order (src/demo.rs METHODS); others follow in name order.
ORDER = [
    "wag",
    "wag+coarse",
    "loci",
    "loci-particles",
    "loci-landmarks-only",
    "loci-baseline",
    "coarse",
    "odometry",
]


def collect(out_dir, name, command, commit):
    with open(os.path.join(out_dir, "summary.json")) as f:
        demo = json.load(f)
    paired = {}
    paired_file = os.path.join(out_dir, "compare", "paired.csv")
    if os.path.exists(paired_file):
        with open(paired_file, newline="") as f:
            for row in csv.DictReader(f):
                paired[(row["a"], row["b"], row["metric"])] = row
    methods = []
    ref = next((r for r in REFERENCES if r in demo["methods"]), None)
    for method, s in demo["methods"].items():
        entry = {"name": method, "description": s.get("description", "")}
        for m in METRICS:
            entry[m] = {"mean": s[m]["mean"], "ci95": s[m]["ci95"]}
        ev = s.get("evaluation", {})
        # A run without observation sources (odometry only) observes nothing.
        entry["observations"] = (
            ev.get("observations", "unknown") if ev.get("sources", [None]) else "none"
        )
        entry["truth_seen_by"] = ev.get("truth_seen_by", [])
        diffs = {}
        for m in METRICS:
            # paired.csv holds each pair once, a before b in folder order: flip as needed.
            if (method, ref, m) in paired:
                r, sign = paired[(method, ref, m)], 1.0
            elif (ref, method, m) in paired:
                r, sign = paired[(ref, method, m)], -1.0
            else:
                continue
            diffs[m] = {
                "mean_diff": sign * float(r["mean_diff"]),
                "ci95": float(r["ci95"]) if r["ci95"] else None,
                "paths": int(r["paths"]),
            }
        if diffs:
            entry["minus_reference"] = diffs
        methods.append(entry)
    rank = lambda m: (ORDER.index(m["name"]) if m["name"] in ORDER else len(ORDER), m["name"])
    config = demo["config"]
    return {
        "name": name,
        "command": command,
        "commit": commit,
        "map": demo["map"],
        "paths": config["paths"],
        "length_m": config["length_m"],
        "seed": config["seed"],
        "sim_style": config.get("sim_style"),
        "reference": ref,
        "methods": sorted(methods, key=rank),
    }


def pm(x):
    if x is None or x.get("ci95") is None:
        return "%.1f" % x["mean"]
    return "%.1f ± %.1f" % (x["mean"], x["ci95"])


def diff(x):
    if x is None:
        return "—"
    if x["ci95"] is None:
        return "%+.1f" % x["mean_diff"]
    return "%+.1f ± %.1f" % (x["mean_diff"], x["ci95"])


def table(result):
    ref = result["reference"]
    lines = [
        "| method | EDC₁₀₀ (m) | EDC₁₀₀ − %s, paired (m) | EDC₅₀ (m) | final error (m) | final error − %s, paired (m) | observations |"
        % (ref, ref),
        "|---|---|---|---|---|---|---|",
    ]
    for m in result["methods"]:
        d = m.get("minus_reference", {})
        lines.append(
            "| %s | %s | %s | %s | %s | %s | %s |"
            % (
                m["name"],
                pm(m["edc_100_m"]),
                diff(d.get("edc_100_m")),
                pm(m["edc_50_m"]),
                pm(m["final_error_m"]),
                diff(d.get("final_error_m")),
                m["observations"],
            )
        )
    lines.append("")
    lines.append(
        "*%d paths of %.0f m, seed %d, simulator style %s, on %s (%s landmarks, %.2f km²); `%s` at %s. Mean ± 1.96·SEM over paths; the differences are paired per path (negative: lower than %s).*"
        % (
            result["paths"],
            result["length_m"],
            result["seed"],
            result["sim_style"],
            result["map"]["source"],
            format(result["map"]["landmarks"], ","),
            result["map"]["area_km2"],
            result["command"],
            (result["commit"] or "an uncommitted tree")[:12],
            ref,
        )
    )
    return "\n".join(lines)


def render(check):
    summaries = {}
    for f in sorted(os.listdir(RESULTS)):
        if f.endswith(".json"):
            with open(os.path.join(RESULTS, f)) as fh:
                r = json.load(fh)
            if "methods" in r:  # a demo summary (others: e.g. the wag-sim calibration)
                summaries[r["name"]] = r
    docs = [os.path.join(ROOT, "README.md")] + [
        os.path.join(ROOT, "docs", f)
        for f in sorted(os.listdir(os.path.join(ROOT, "docs")))
        if f.endswith(".md")
    ]
    block = re.compile(r"<!-- results:([\w.-]+) -->\n(.*?)<!-- /results:\1 -->", re.S)
    bad = []
    used = set()
    for path in docs:
        with open(path) as f:
            text = f.read()

        def replace(m):
            name = m.group(1)
            if name not in summaries:
                bad.append("%s: block %s has no docs/results/%s.json" % (path, name, name))
                return m.group(0)
            used.add(name)
            want = table(summaries[name]) + "\n"
            if m.group(2) != want:
                bad.append("%s: block %s differs from docs/results/%s.json" % (path, name, name))
            return "<!-- results:%s -->\n%s<!-- /results:%s -->" % (name, want, name)

        new = block.sub(replace, text)
        if not check and new != text:
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                f.write(new)
            os.replace(tmp, path)
    for line in bad:
        print(line, file=sys.stderr)
    if check and bad:
        print("run `python3 scripts/results.py render` after updating docs/results/", file=sys.stderr)
        return 1
    print("%d result tables %s" % (len(used), "match their summaries" if check else "rendered"))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("out_dir")
    c.add_argument("name")
    c.add_argument("--command", required=True)
    c.add_argument("--commit", default=None)
    c.add_argument("-o", "--output", default=None)
    r = sub.add_parser("render")
    r.add_argument("--check", action="store_true")
    a = ap.parse_args()
    if a.cmd == "collect":
        result = collect(a.out_dir, a.name, a.command, a.commit)
        text = json.dumps(result, indent=1, ensure_ascii=False) + "\n"
        if a.output == "-":
            sys.stdout.write(text)
        else:
            path = a.output or os.path.join(RESULTS, a.name + ".json")
            os.makedirs(os.path.dirname(path), exist_ok=True)
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                f.write(text)
            os.replace(tmp, path)
            print("wrote", path)
        return 0
    return render(a.check)


if __name__ == "__main__":
    sys.exit(main())
