"""Build C sources of the package into a cached shared library for ctypes.

Contract: :func:`shared_library` compiles ``sources`` (with every ``*.h`` beside them) with
``$CC`` (default ``gcc``) and ``flags`` into ``<cache>/<name>-<hash>.so`` on first use and returns
its path; the hash covers the sources' and headers' text, the flags, the compiler's ``--version``
and, with ``-march=native``, the target's feature macros, so a changed source, compiler or CPU
gets its own build. The cache folder is ``$RIGTWIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/rigtwin``,
else ``~/.cache/rigtwin``. The library is written to a temporary file and renamed (concurrent
builds are safe); ``<name>-<hash>.build.json`` beside it keeps the command and the compiler's
warnings. ``werror=True`` adds ``-Werror`` (the tests). A compiler that is missing or fails is
the caller's error class with one line naming the command and the compiler's last message; so is
a cache folder that cannot be written (set ``$RIGTWIN_CACHE_DIR``).
Only the standard library, :mod:`pipeline.atomic` and :mod:`pipeline.errors` are imported.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import subprocess
from collections.abc import Sequence
from pathlib import Path

from pipeline.atomic import atomic_path, default_mode, write_json
from pipeline.errors import RigtwinError

__all__ = ["shared_library", "cache_dir", "compiler"]


def cache_dir() -> Path:
    """Where built libraries are kept (module docstring)."""
    if os.environ.get("RIGTWIN_CACHE_DIR"):
        return Path(os.environ["RIGTWIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rigtwin"


def compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``."""
    return os.environ.get("CC", "gcc")


@functools.lru_cache(maxsize=None)
def _identity(cc: str, native: bool) -> str:
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    if not native:
        return version
    macros = subprocess.run([cc, "-march=native", "-dM", "-E", "-x", "c", os.devnull], capture_output=True,
                            text=True, timeout=60).stdout
    return version + "\n".join(sorted(macros.splitlines()))


def shared_library(name: str, sources: Sequence[Path], flags: Sequence[str], *, error: type[RigtwinError],
                   werror: bool = False) -> Path:
    """The path of the built library (module docstring); raises ``error`` when it cannot be built."""
    cc = compiler()
    sources = [Path(s) for s in sources]
    flags = [*flags, "-fPIC", "-shared", "-Wall", "-Wextra", *(["-Werror"] if werror else [])]
    headers = sorted({h for s in sources for h in s.parent.glob("*.h")})
    try:
        ident = _identity(cc, "-march=native" in flags)
    except (OSError, subprocess.SubprocessError) as e:
        raise error(f"the C compiler {cc!r} is not usable ({e}); install gcc or set $CC") from e
    h = hashlib.sha256()
    for part in [*(p.read_text() for p in [*sources, *headers]), " ".join(flags), ident, platform.machine()]:
        h.update(part.encode())
        h.update(b"\0")
    target = cache_dir() / f"{name}-{h.hexdigest()[:16]}.so"
    if target.exists():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        return _compile(cc, flags, sources, name, target, error)
    except OSError as e:
        raise error(f"cannot build {name} into {target.parent} ({e.strerror or e}); set $RIGTWIN_CACHE_DIR to a "
                    "writable folder") from None


def _compile(cc: str, flags: list[str], sources: list[Path], name: str, target: Path,
             error: type[RigtwinError]) -> Path:
    with atomic_path(target, mode=default_mode(directory=True)) as tmp:
        cmd = [cc, *flags, "-o", str(tmp), *(str(s) for s in sources), "-lm"]
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
        except (OSError, subprocess.SubprocessError) as e:
            raise error(f"the C compiler {cc!r} is not usable ({e}); install gcc or set $CC") from e
        if res.returncode != 0:
            lines = [ln for ln in res.stderr.strip().splitlines() if "error" in ln] or res.stderr.strip().splitlines()
            raise error(f"{cc} failed building {name} from {', '.join(s.name for s in sources)} "
                        f"(exit {res.returncode}): {(lines or [''])[0]}")
        write_json(target.with_suffix(".build.json"),
                   {"command": [cc, *flags, "-o", target.name, *(s.name for s in sources), "-lm"],
                    "warnings": res.stderr.strip()})
    return target
