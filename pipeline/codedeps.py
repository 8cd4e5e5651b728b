"""Which of the package's files a module's code can run: the source of DVC deps and fingerprints.

Contract: :func:`code_files` walks the ``import`` statements of a ``pipeline`` module — at any
depth of the file, function-level (lazy) imports included — and of every ``pipeline`` module they
name, transitively, with each package's ``__init__.py``; it returns their paths relative to the
repository root (``pipeline/training/population.py``), sorted. A module-level
``__runs__ = ("pipeline.x", ...)`` names modules a module runs in a subprocess (``rigtwin sim-rig``
behind :mod:`pipeline.rig.process`): they count as imported. Non-Python files the code reads
as part of a package come along: C sources and headers beside a loaded module
(``population_kernel.c``) and every file in a data folder without ``__init__.py`` inside a loaded
package (``pipeline/experiments/designs/*.yaml``). It reads files as text (``ast``), imports
nothing, and over-approximates (an import in a branch that never runs still counts), which is the
safe side for a cache key. :func:`covered` says whether a list of DVC deps (files or folders)
covers a set of paths; :func:`hash_files` is the fingerprint of their contents.
"""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from pathlib import Path

__all__ = ["ROOT", "code_files", "covered", "uncovered", "compact", "hash_files", "update_dvc_yaml"]

#: The repository root (the folder that holds the ``pipeline`` package).
ROOT = Path(__file__).resolve().parents[1]
_DATA_SUFFIXES = (".c", ".h")


def _module_file(module: str) -> Path | None:
    path = ROOT.joinpath(*module.split("."))
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    return None


def _imports(path: Path, module: str) -> set[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([base] if base else [])])
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)  # a submodule, or a name in base
        elif (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__runs__" for t in node.targets)
              and isinstance(node.value, (ast.Tuple, ast.List))):
            names.update(e.value for e in node.value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str))
    return {n for n in names if n == "pipeline" or n.startswith("pipeline.")}


def code_files(*modules: str) -> list[str]:
    """The files (relative to :data:`ROOT`) the code of ``modules`` can load (module docstring)."""
    seen: set[str] = set()
    files: set[Path] = set()
    todo = list(modules)
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        parts = module.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parents run their __init__
        path = _module_file(module)
        if path is None:
            continue  # a name inside a module (``from pipeline.x import Name``)
        files.add(path)
        todo.extend(_imports(path, module))
    for path in list(files):
        folder = path.parent
        files.update(p for p in folder.iterdir() if p.suffix in _DATA_SUFFIXES and p.is_file())
        if path.name == "__init__.py":
            for sub in folder.iterdir():
                if sub.is_dir() and not (sub / "__init__.py").exists() and sub.name != "__pycache__":
                    files.update(p for p in sub.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    return sorted(p.relative_to(ROOT).as_posix() for p in files)


def uncovered(paths: Iterable[str], deps: Iterable[str]) -> list[str]:
    """The ``paths`` that no dep (a file, or a folder that contains them) covers."""
    folders = [d.rstrip("/") + "/" for d in deps]
    exact = set(deps)
    return sorted(p for p in paths if p not in exact and not any(p.startswith(f) for f in folders))


def covered(paths: Iterable[str], deps: Iterable[str]) -> bool:
    return not uncovered(paths, deps)


def hash_files(paths: Iterable[str]) -> str:
    """sha256 over each file's relative path and bytes, in sorted order."""
    h = hashlib.sha256()
    for rel in sorted(paths):
        h.update(rel.encode() + b"\0" + (ROOT / rel).read_bytes())
    return h.hexdigest()


def compact(paths: Iterable[str]) -> list[str]:
    """``paths`` as DVC deps: a folder wherever every file of it (recursively, caches aside) is
    among ``paths``, else the files."""
    want = set(paths)
    out: set[str] = set()
    for rel in sorted(want):
        parts = rel.split("/")
        best = rel
        for i in range(len(parts) - 1, 1, -1):  # the widest folder below pipeline/ that is whole
            folder = ROOT.joinpath(*parts[:i])
            inside = {p.relative_to(ROOT).as_posix() for p in folder.rglob("*")
                      if p.is_file() and "__pycache__" not in p.parts}
            if inside <= want:
                best = "/".join(parts[:i])
        out.add(best)
    return sorted(d for d in out if not any(d != o and d.startswith(o + "/") for o in out))


def update_dvc_yaml(path: Path) -> list[str]:
    """Rewrite, in the DVC file at ``path``, each stage's ``pipeline/`` deps lines to
    :func:`compact` of its command's module's :func:`code_files` (other lines, comments and
    order stay); returns the stages that changed. The file is replaced atomically."""
    import re

    from pipeline.atomic import write_text

    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    out: list[str] = []
    old: dict[str, list[str]] = {}
    new: dict[str, list[str]] = {}
    stage, module, in_deps, written = "", "", False, False
    for line in lines:
        m = re.match(r"^  (\w[\w-]*):\s*$", line)
        if m:
            stage, module, in_deps = m.group(1), "", False
        cmd = re.search(r"python -m (pipeline\.stages\.\w+)", line) if line.startswith("    cmd:") else None
        if cmd:
            module = cmd.group(1)
        if re.match(r"^    \w+:", line):
            in_deps, written = line.strip() == "deps:", False
        if in_deps and module and line.startswith("      - pipeline/"):
            old.setdefault(stage, []).append(line)
            if not written:
                new[stage] = [f"      - {d}\n" for d in compact(code_files(module))]
                out.extend(new[stage])
                written = True
            continue
        out.append(line)
    changed = sorted(name for name in new if new[name] != old[name])
    if changed:
        write_text(path, "".join(out))
    return changed


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.codedeps MODULE...``: the deps lines that cover the modules' code."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if not args:
        print("usage: python -m pipeline.codedeps MODULE [MODULE...] | --update dvc.yaml", file=sys.stderr)
        return 2
    if args[0] == "--update":
        for name in args[1:] or ["dvc.yaml"]:
            done = update_dvc_yaml(Path(name))
            print(f"{name}: deps of {', '.join(done)} rewritten" if done else f"{name}: deps already cover the code")
        return 0
    for dep in compact(code_files(*args)):
        print(f"      - {dep}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
