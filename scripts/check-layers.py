#!/usr/bin/env python3
"""Checks the workspace's layering against ARCHITECTURE.md.

ARCHITECTURE.md lists the library crates in layer order in the fenced block after the
marker `<!-- layers -->`, one crate per line, top (lowest) layer first. A library crate may
depend (normal or build dependency; dev-dependencies are test-only and exempt) only on
crates listed *above* it. Crates not in the list (the `loci` binary, example and test
plugins: crates that build a `cdylib`) sit below every listed crate and may depend on any of
them, but no listed crate may depend on them. Every other workspace crate must be listed, so
a new crate cannot skip the check. A line's `# only: a, b` comment names the only crates that
may depend on it (the plugin host: plugins link the SDK, never the loader).

It also checks the code's size, counted over non-test, non-comment, non-blank Rust lines
(inline `#[cfg(test)]` modules, `tests/` folders, `tests.rs` files, fixtures and `fuzz/`
excluded): the binary's `src/` at most 18 % of the workspace, no file above 600 lines, no
non-test function above 100 lines.

It also refuses a circle between the top-level modules of the binary (`src/main.rs`) and of
`loci-eval` (`eval/src/lib.rs`): module A uses module B when a file of A names `crate::B`
(or `crate::{…, B, …}`) outside comments.

Exit status 1 with one line per violation; 0 when the layering holds.
"""
import json
import pathlib
import re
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
    order, only = [], {}
    for line in text[start:end].splitlines():
        name, _, comment = line.partition("#")
        name = name.strip()
        if not name:
            continue
        order.append(name)
        comment = comment.strip()
        if comment.startswith("only:"):
            only[name] = {c.strip() for c in comment[len("only:"):].split(",") if c.strip()}
    return order, only


MAX_BINARY_SHARE = 0.18
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 100

FN_RE = re.compile(
    r'(\s*)(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?'
    r'(?:extern\s+"C"\s+)?fn\s+(\w+)'
)


def test_module_lines(lines):
    """Indices of the lines of inline `#[cfg(test)] mod … { … }` blocks and of
    `#[cfg(test)] mod …;` declarations."""
    skip, i = set(), 0
    while i < len(lines):
        if lines[i].strip().startswith("#[cfg(test)]"):
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            if j < len(lines) and re.match(r"\s*(pub\s+)?mod\s+\w+\s*;", lines[j]):
                skip.update(range(i, j + 1))
                i = j + 1
                continue
            if j < len(lines) and re.match(r"\s*(pub\s+)?mod\s+\w+\s*\{", lines[j]):
                depth, k = 0, j
                while k < len(lines):
                    depth += lines[k].count("{") - lines[k].count("}")
                    if depth <= 0 and k > j:
                        break
                    k += 1
                skip.update(range(i, k + 1))
                i = k + 1
                continue
        i += 1
    return skip


def long_functions(text):
    """(name, first line, code lines) of every non-test function of `text` longer than
    MAX_FUNCTION_LINES code lines (rustfmt layout: the body closes at the `fn`'s indent)."""
    lines = text.split("\n")
    skip = test_module_lines(lines)
    out = []
    for i, line in enumerate(lines):
        m = FN_RE.match(line)
        if i in skip or not m:
            continue
        indent = len(m.group(1))
        j = i
        while j < len(lines) and "{" not in lines[j] and not lines[j].rstrip().endswith(";"):
            j += 1
        if j >= len(lines) or "{" not in lines[j] or lines[j].rstrip().endswith("}"):
            continue  # a declaration, or a one-line body
        k = j + 1
        while k < len(lines) and not (
            lines[k].startswith(" " * indent + "}")
            and len(lines[k]) - len(lines[k].lstrip()) == indent
        ):
            k += 1
        n = sum(1 for x in lines[i : k + 1] if x.strip() and not x.strip().startswith("//"))
        if n > MAX_FUNCTION_LINES:
            out.append((m.group(2), i + 1, n))
    return out


def code_lines(text):
    """The lines of Rust source `text` that are code: not blank, not a comment, not inside an
    inline `#[cfg(test)]` module."""
    lines = text.splitlines()
    skip = test_module_lines(lines)
    out, in_block = 0, False
    for i, line in enumerate(lines):
        if i in skip:
            continue
        s = line.strip()
        if in_block:
            in_block = "*/" not in s
        elif s.startswith("/*"):
            in_block = "*/" not in s
        elif s and not s.startswith("//"):
            out += 1
    return out


def code_size():
    """(lines of the binary's src/, lines of the workspace, {file: lines} over the limit,
    [(file, function, line, lines)] over the function limit)."""
    total, binary, big, long_fns = 0, 0, {}, []
    for path in sorted(ROOT.rglob("*.rs")):
        rel = path.relative_to(ROOT)
        parts = rel.parts
        if parts[0] in ("target", "fuzz") or "tests" in parts or "fixtures" in parts:
            continue
        if path.name == "tests.rs":
            continue
        text = path.read_text(encoding="utf-8")
        n = code_lines(text)
        long_fns.extend((str(rel), *f) for f in long_functions(text))
        total += n
        if parts[0] == "src":
            binary += n
        if n > MAX_FILE_LINES:
            big[str(rel)] = n
    return binary, total, big, long_fns


def module_graph(root, root_file):
    """Top-level modules of the crate rooted at `root/root_file` and which others each uses."""
    text = (root / root_file).read_text(encoding="utf-8")
    mods = re.findall(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", text, re.M)
    graph = {}
    for m in mods:
        files = [root / f"{m}.rs"] if (root / f"{m}.rs").exists() else []
        if (root / m).is_dir():
            files += sorted((root / m).rglob("*.rs"))
        uses = set()
        for f in files:
            body = re.sub(r"//[^\n]*", "", f.read_text(encoding="utf-8"))
            names = re.findall(r"crate::(\w+)", body)
            for group in re.findall(r"crate::\{([^}]*)\}", body):
                names += re.findall(r"(\w+)", group)
            uses |= {n for n in names if n in mods and n != m}
        graph[m] = uses
    return graph


def circles(graph):
    """Strongly connected components of more than one module (Tarjan), sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(n):
        index[n] = low[n] = len(index)
        stack.append(n)
        on_stack.add(n)
        for w in sorted(graph.get(n, ())):
            if w not in index:
                visit(w)
                low[n] = min(low[n], low[w])
            elif w in on_stack:
                low[n] = min(low[n], index[w])
        if low[n] == index[n]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == n:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for n in sorted(graph):
        if n not in index:
            visit(n)
    return sorted(found)


def main():
    order, only = layers()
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
        is_cdylib = any("cdylib" in t["crate_types"] for t in p["targets"])
        if name not in rank and name != "loci" and not is_plugin and not is_cdylib:
            problems.append(f"`{name}` is not in the layer list of ARCHITECTURE.md")
        for d in p["dependencies"]:
            dep = d["name"]
            if dep not in members or d.get("kind") == "dev":
                continue
            if dep in only and name not in only[dep]:
                allowed = ", ".join(f"`{c}`" for c in sorted(only[dep]))
                problems.append(f"`{name}` depends on `{dep}`, which only {allowed} may depend on")
            if name in rank:
                if dep not in rank:
                    problems.append(f"`{name}` depends on `{dep}`, which is below every layer")
                elif rank[dep] >= rank[name]:
                    problems.append(
                        f"`{name}` (layer {rank[name] + 1}) depends on `{dep}` (layer {rank[dep] + 1}): "
                        "a crate may depend only on crates above it in ARCHITECTURE.md"
                    )
    crates = {"the binary": (ROOT / "src", "main.rs"), "loci-eval": (ROOT / "eval" / "src", "lib.rs")}
    for label, (root, root_file) in crates.items():
        for comp in circles(module_graph(root, root_file)):
            problems.append(f"module circle in {label}: {' <-> '.join(comp)}")
    binary, total, big, long_fns = code_size()
    share = binary / max(total, 1)
    if share > MAX_BINARY_SHARE:
        problems.append(
            f"the binary's src/ is {binary} of {total} code lines ({share:.1%}), more than "
            f"{MAX_BINARY_SHARE:.0%}: library logic belongs in a library crate"
        )
    for rel, n in big.items():
        problems.append(f"{rel} has {n} code lines, more than {MAX_FILE_LINES}: split it")
    for rel, name, line, n in long_fns:
        problems.append(
            f"{rel}:{line}: fn {name} has {n} code lines, more than {MAX_FUNCTION_LINES}: split it"
        )
    for line in problems:
        print(f"layering: {line}", file=sys.stderr)
    if problems:
        sys.exit(1)
    print(
        f"layering: {len(order)} crates in order, {len(members)} workspace members checked, "
        "no module circle in the binary or loci-eval; "
        f"binary {binary} of {total} code lines ({share:.1%}), no file above {MAX_FILE_LINES}, "
        f"no function above {MAX_FUNCTION_LINES}"
    )


if __name__ == "__main__":
    main()
