#!/usr/bin/env python3
"""Checks the shell's layering (docs/design.md §2): no module imports from a layer above its own,
and no two source files import each other, directly or through others.

It reads shell/src as text: every `use` path and every inline `crate::…`/`super::…` path of a
file (outside its `#[cfg(test)]` module) is resolved to the file that defines it, following
`pub use` re-exports to the file they come from. A `mod child;` declaration is not an import, so
a child file may add `impl` blocks to its parent's types. The CLI (shell/src/cli, part of the
binary) imports the library as `dembpo::…`.

Exit status 0 when the code matches the table below, 1 with one line per violation otherwise.
"""

import collections
import os
import re
import sys

ROOT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "shell", "src"
)

# The layers of docs/design.md §2, bottom first. A file belongs to the unit with the longest
# matching module prefix; it may import from units of lower layers and from its own unit.
LAYERS = [
    ("", "util", "files", "host", "tfevents"),
    ("checkpoint", "nn::backend::vmath"),
    ("nn::scalar", "nn::error"),
    ("nn::backend",),
    ("nn", "env"),
    ("model",),
    ("rl::run_lock",),
    ("rl::replay", "rl::run_dir"),
    ("rl::config",),
    ("rl::error", "rl::stream", "rl::sac", "rl::memory", "rl::tensorboard"),
    ("rl::network_files",),
    ("rl::learner",),
    ("rl::learners",),
    ("rl::eval", "rl::resume", "rl::fault", "rl::run_weights"),
    ("rl::observer", "rl::budget"),
    ("rl::train",),
    ("rl::checkpoint_export", "rl"),
    ("firmware", "report", "slurm"),
    ("cli", "main"),
]
LEVEL = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def modules():
    """Module path (tuple) → file, for every .rs file under ROOT."""
    out = {}
    for d, _, fs in os.walk(ROOT):
        for f in fs:
            if not f.endswith(".rs"):
                continue
            path = os.path.join(d, f)
            parts = os.path.relpath(path, ROOT)[:-3].split(os.sep)
            if parts[-1] == "mod":
                parts = parts[:-1]
            if parts == ["lib"]:
                parts = []
            out[tuple(parts)] = path
    return out


def strip_literals(text):
    """`text` with comments removed and string and char literals emptied (so that a `//` or a
    path inside a string is not read as code)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
        elif (m := re.match(r'b?r(#*)"', text[i:])) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = text.find('"' + m.group(1), i + m.end())
            out.append('""')
            i = n if end < 0 else end + 1 + len(m.group(1))
        elif c == '"':
            i += 1
            while i < n and text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            out.append('""')
            i += 1
        elif c == "'" and (m := re.match(r"'(\\(x[0-9a-fA-F]{2}|u\{[0-9a-fA-F]+\}|.)|[^\\'])'", text[i:], re.S)):
            out.append("' '")
            i += m.end()
        else:
            out.append(c)
            i += 1
    return "".join(out)


def code_of(path):
    """The file without comments, string contents, its `#[cfg(test)]` module and macro bodies."""
    text = strip_literals(open(path, encoding="utf-8").read())
    m = re.search(r"#\[cfg\(test\)\]\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", text)
    if m:
        text = text[: m.start()]
    # A macro's paths resolve where it is expanded, not where it is written.
    while (m := re.search(r"macro_rules!\s*\w+\s*\{", text)) is not None:
        depth, i = 0, m.end() - 1
        while i < len(text):
            depth += text[i] == "{"
            depth -= text[i] == "}"
            i += 1
            if depth == 0:
                break
        text = text[: m.start()] + text[i:]
    return text


def use_paths(tree):
    """`a::{b, c::{d as e}}` → [[a, b], [a, c, d]]."""
    tree = re.sub(r"\s+as\s+\w+", "", tree)
    tree = re.sub(r"\s+", "", tree)
    out = []

    def walk(prefix, t):
        m = re.match(r"^(.*?)::\{(.*)\}$", t) or re.match(r"^()\{(.*)\}$", t)
        if m:
            head = [p for p in m.group(1).split("::") if p]
            depth, cur, items = 0, "", []
            for ch in m.group(2):
                depth += ch == "{"
                depth -= ch == "}"
                if ch == "," and depth == 0:
                    items.append(cur)
                    cur = ""
                else:
                    cur += ch
            items.append(cur)
            for it in items:
                if it:
                    walk(prefix + head, it)
            return
        out.append(prefix + [p for p in t.split("::") if p])

    walk([], tree)
    return out


def absolute(path, here, mods):
    """An import path as seen from module `here`, made absolute (None: another crate)."""
    if not path:
        return None
    if path[0] in ("crate", "dembpo"):
        return list(path[1:])
    if path[0] == "self":
        return list(here) + path[1:]
    if path[0] == "super":
        cur = list(here)
        while path and path[0] == "super":
            cur = cur[:-1]
            path = path[1:]
        return cur + path
    if tuple(list(here) + [path[0]]) in mods:
        return list(here) + path
    return None


def main():
    mods = modules()
    is_dir_module = {m: p.endswith(("mod.rs", "lib.rs", "main.rs")) for m, p in mods.items()}
    codes = {m: code_of(p) for m, p in mods.items()}

    def scope(m):
        """The module a file's relative paths start from."""
        return m if is_dir_module[m] or not m else m

    # Re-exports: module → name → absolute path.
    reexports = collections.defaultdict(dict)
    for m, code in codes.items():
        for u in re.finditer(r"\bpub(\([^)]*\))?\s+use\s+([^;]+);", code):
            for p in use_paths(u.group(2)):
                a = absolute(p, scope(m), mods)
                if a:
                    reexports[m][p[-1]] = a

    def resolve(path, seen=0):
        """The file (module) that defines `path`."""
        for i in range(len(path), -1, -1):
            head = tuple(path[:i])
            if head in mods:
                if i < len(path) and path[i] in reexports.get(head, {}) and seen < 10:
                    return resolve(reexports[head][path[i]] + path[i + 1 :], seen + 1)
                return head
        return None

    edges = collections.defaultdict(set)
    for m, code in codes.items():
        found = []
        for u in re.finditer(r"\buse\s+([^;]+);", code):
            found += use_paths(u.group(1))
        for u in re.finditer(r"\b(crate|super|dembpo)((?:::\w+)+)", code):
            found.append([u.group(1)] + u.group(2).split("::")[1:])
        # `child::item` written inline in a folder's own file
        for u in re.finditer(r"(?<![\w:])([a-z_]\w*)((?:::\w+)+)", code):
            if tuple(list(scope(m)) + [u.group(1)]) in mods and is_dir_module[m]:
                found.append(["self", u.group(1)] + u.group(2).split("::")[1:])
        for p in found:
            a = absolute(p, scope(m), mods)
            if a is None:
                continue
            t = resolve(a)
            if t is not None and t != m and t != ():
                edges[m].add(t)

    def unit(m):
        name = "::".join(m)
        best = None
        for u in LEVEL:
            if name == u or name.startswith(u + "::") or (u == "" and not name):
                if best is None or len(u) > len(best):
                    best = u
        return best

    problems = []
    for m in sorted(mods):
        if unit(m) is None:
            problems.append(f"{'::'.join(m)} is in no layer: add it to LAYERS and docs/design.md §2")
    for m, ts in sorted(edges.items()):
        for t in sorted(ts):
            um, ut = unit(m), unit(t)
            if um == ut or um is None or ut is None:
                continue
            if LEVEL[ut] >= LEVEL[um]:
                problems.append(
                    f"{'::'.join(m) or 'crate'} (layer {LEVEL[um]}, {um}) imports "
                    f"{'::'.join(t)} (layer {LEVEL[ut]}, {ut})"
                )

    # Circles between files: strongly connected components of the import graph.
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(mods):
        if v not in index:
            visit(v)
    for c in comps:
        problems.append("import circle: " + " ↔ ".join(sorted("::".join(x) for x in c)))

    for p in problems:
        print(p)
    n_edges = sum(len(t) for t in edges.values())
    if problems:
        print(f"check-layers: {len(problems)} problem(s) in {len(mods)} files")
        return 1
    print(f"check-layers: {len(mods)} files, {n_edges} imports, layers point down, no circles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
