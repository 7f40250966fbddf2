#!/usr/bin/env python3
"""Checks the workspace's layering against ARCHITECTURE.md.

ARCHITECTURE.md lists the library crates in layer order in the fenced block after the
marker `<!-- layers -->`, one crate per line, top (lowest) layer first. A library crate may
depend (normal or build dependency; dev-dependencies are test-only and exempt) only on
crates listed *above* it. Crates not in the list (the `loci` binary, example and test
plugins) sit below every listed crate and may depend on any of them, but no listed crate may
depend on them. Every workspace crate whose name starts with `loci-` and that is not a
plugin must be listed, so a new crate cannot skip the check.

Exit status 1 with one line per violation; 0 when the layering holds.
"""
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def layers():
    text = (ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8")
    marker = text.find("<!-- layers -->")
    if marker < 0:
        sys.exit("ARCHITECTURE.md: no `<!-- layers -->` block")
    start = text.index("```", marker)
    start = text.index("\n", start) + 1
    end = text.index("```", start)
    names = [l.split("#")[0].strip() for l in text[start:end].splitlines()]
    return [n for n in names if n]


def main():
    order = layers()
    rank = {name: i for i, name in enumerate(order)}
    meta = json.loads(
        subprocess.run(
            ["cargo", "metadata", "--no-deps", "--format-version", "1"],
            cwd=ROOT,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    members = {p["name"]: p for p in meta["packages"]}
    problems = []
    for name in order:
        if name not in members:
            problems.append(f"ARCHITECTURE.md lists `{name}`, which is not a workspace crate")
    for name, p in sorted(members.items()):
        is_plugin = any("cdylib" in t["crate_types"] for t in p["targets"]) and not any(
            "lib" in t["crate_types"] or "rlib" in t["crate_types"] for t in p["targets"]
        )
        if name not in rank and name != "loci" and not name.startswith(("loci-plugin-", "loci-test-plugin-")) and not is_plugin:
            problems.append(f"`{name}` is not in the layer list of ARCHITECTURE.md")
        for d in p["dependencies"]:
            dep = d["name"]
            if dep not in members or d.get("kind") == "dev":
                continue
            if name in rank:
                if dep not in rank:
                    problems.append(f"`{name}` depends on `{dep}`, which is below every layer")
                elif rank[dep] >= rank[name]:
                    problems.append(
                        f"`{name}` (layer {rank[name] + 1}) depends on `{dep}` (layer {rank[dep] + 1}): "
                        "a crate may depend only on crates above it in ARCHITECTURE.md"
                    )
    for line in problems:
        print(f"layering: {line}", file=sys.stderr)
    if problems:
        sys.exit(1)
    print(f"layering: {len(order)} crates in order, {len(members)} workspace members checked")


if __name__ == "__main__":
    main()
