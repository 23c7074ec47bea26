#!/usr/bin/python3
"""Checks that the README shows the compiled C++ example, character for character.

The README marks each code block that is a file of the repository with a line
    <!-- cpp-example: examples/cpp/stepper/main.cpp -->
followed (after any text) by a fenced ```cpp block: the block's lines must be
that file's lines exactly. scripts/test_install.sh compiles and runs the file,
so the README's code is code that builds and works. At least the stepper
example must be marked.

usage: scripts/check_readme_cpp.py [README]     (default: README.md of the project)
Exit status 0 if every marked block equals its file, 1 otherwise (saying
which marker, what is missing, or the first differing lines), 2 on bad usage.
"""
import difflib
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
REQUIRED = "examples/cpp/stepper/main.cpp"
MARKER = re.compile(r"^<!--\s*cpp-example:\s*(\S+)\s*-->\s*$")


def check(readme: pathlib.Path) -> list:
    """Returns the list of problems (empty if the README is consistent)."""
    try:
        lines = readme.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        return [f"{readme}: cannot read: {e.strerror}"]
    problems, seen = [], set()
    for i, line in enumerate(lines):
        m = MARKER.match(line)
        if not m:
            continue
        rel = m.group(1)
        seen.add(rel)
        where = f"{readme}:{i + 1} (marker for {rel})"
        try:
            start = next(k for k in range(i + 1, len(lines)) if lines[k].strip() == "```cpp")
        except StopIteration:
            problems.append(f"{where}: no ```cpp block after the marker")
            continue
        between = [k + 1 for k in range(i + 1, start) if MARKER.match(lines[k])]
        if between:
            problems.append(f"{where}: the next ```cpp block (line {start + 1}) comes after "
                            f"another marker (line {between[0]})")
            continue
        try:
            end = next(k for k in range(start + 1, len(lines)) if lines[k].strip() == "```")
        except StopIteration:
            problems.append(f"{where}: the ```cpp block at line {start + 1} is not closed")
            continue
        block = lines[start + 1:end]
        path = ROOT / rel
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            problems.append(f"{where}: cannot read {rel}: {e.strerror}")
            continue
        source = text.splitlines()
        if block != source:
            diff = difflib.unified_diff(source, block, fromfile=rel,
                                        tofile=f"{readme.name} lines {start + 2}-{end}",
                                        lineterm="", n=1)
            shown = list(diff)[:40]
            problems.append(f"{where}: the ```cpp block differs from {rel}:\n" + "\n".join(shown))
    if REQUIRED not in seen:
        problems.append(f"{readme}: no marker line '<!-- cpp-example: {REQUIRED} -->' "
                        f"before the README's C++ example")
    return problems


def main(argv: list) -> int:
    if len(argv) > 2 or (len(argv) == 2 and argv[1].startswith("-")):
        print("usage: scripts/check_readme_cpp.py [README]", file=sys.stderr)
        return 2
    readme = pathlib.Path(argv[1]) if len(argv) == 2 else ROOT / "README.md"
    problems = check(readme)
    for p in problems:
        print(f"check_readme_cpp: {p}", file=sys.stderr)
    if problems:
        return 1
    print(f"check_readme_cpp: ok ({readme.name}'s C++ example is {REQUIRED})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
