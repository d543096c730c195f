#!/usr/bin/env python3
"""The house's shape in numbers (issue #14): the longest Rust functions and files outside the
tests, and the crates whose Cargo.toml names iceoryx2.

    python3 scripts/house.py [REPO] [--top N]

REPO defaults to this checkout; run it on a `git worktree` of an older commit for a "before".
Functions are found by a `fn` line and counted to their closing brace (strings, chars and line
comments are skipped when braces are counted); tests, benches and examples are left out, as
`tests/` is. The duplicates count comes from the `duplicates` tool, not from here.
"""
import os
import re
import subprocess
import sys

FN = re.compile(r'^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+"C"\s+)?fn\s+(\w+)')


def is_production(path):
    parts = path.split("/")
    return not (parts[0] in ("tests", "fuzz") or {"tests", "benches", "examples"} & set(parts))


def functions(root, path):
    lines = open(os.path.join(root, path), encoding="utf-8", errors="replace").read().split("\n")
    for i, line in enumerate(lines):
        m = FN.match(line)
        if not m:
            continue
        depth, opened = 0, False
        for j in range(i, len(lines)):
            s = re.sub(r'"(\\.|[^"\\])*"', '""', lines[j])
            s = re.sub(r"'(\\.|[^'\\])'", "''", re.sub(r"//.*", "", s))
            for ch in s:
                if ch == "{":
                    depth, opened = depth + 1, True
                elif ch == "}":
                    depth -= 1
                elif ch == ";" and not opened:
                    break  # a declaration without a body
            else:
                if opened and depth == 0:
                    yield j - i + 1, m.group(7), f"{path}:{i + 1}"
                    break
                continue
            break


def code_lines(root, path):
    """Lines of `path` before its `#[cfg(test)] mod tests` (all of it when it has none)."""
    lines = open(os.path.join(root, path), encoding="utf-8", errors="replace").read().split("\n")
    for i in range(len(lines) - 1):
        if lines[i].strip() == "#[cfg(test)]" and lines[i + 1].lstrip().startswith("mod tests"):
            return i
    return len(lines)


def main():
    args = sys.argv[1:]
    top = 10
    if "--top" in args:
        k = args.index("--top")
        top = int(args[k + 1])
        del args[k : k + 2]
    root = args[0] if args else os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    files = subprocess.run(["git", "-C", root, "ls-files"], capture_output=True, text=True, check=True).stdout.split()
    rust = [f for f in files if f.endswith(".rs") and is_production(f)]
    fns = sorted((f for p in rust for f in functions(root, p)), reverse=True)
    print(f"production functions: {len(fns)}; over 80 lines: {sum(n > 80 for n, _, _ in fns)}")
    for n, name, where in fns[:top]:
        print(f"  {n:5d}  {name}  {where}")
    sizes = sorted(((code_lines(root, p), p) for p in rust), reverse=True)
    print(f"production Rust files: {len(rust)}; over 500 lines without their test module: "
          f"{sum(n > 500 for n, _ in sizes)}")
    for n, p in sizes[:top]:
        print(f"  {n:5d}  {p}")
    tomls = [f for f in files if f.endswith("Cargo.toml") and f != "Cargo.toml"]
    named = [t for t in tomls if re.search(r"^iceoryx2\s*[=.]", open(os.path.join(root, t)).read(), re.M)]
    print("crates whose Cargo.toml names the iceoryx2 runtime:", ", ".join(sorted(named)) or "none")
    small = [t for t in tomls if t not in named and "iceoryx2" in open(os.path.join(root, t)).read()]
    print("crates naming only small iceoryx2 crates:", ", ".join(sorted(small)) or "none")


if __name__ == "__main__":
    main()
