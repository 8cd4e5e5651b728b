"""Select the size profile in params.yaml: ``python -m pipeline.profile PARAMS NAME``.

``make repro PROFILE=quick|standard|paper`` calls this before ``dvc repro``. It rewrites only the
top-level ``profile:`` line (comments and everything else stay as they are), atomically, and only
when the value changes — so DVC sees a params change exactly when the profile changes, and the
profile that produced the outputs is the one recorded in params.yaml and dvc.lock.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from pipeline.atomic import write_text
from pipeline.config import PROFILES

_LINE = re.compile(r"^profile:[ \t]*([A-Za-z_]+)?[ \t]*(#.*)?$", re.MULTILINE)


def set_profile(path: Path, name: str) -> bool:
    """Set ``profile: name`` in ``path``; returns True when the file changed."""
    if name not in PROFILES:
        raise ValueError(f"profile: expected one of {list(PROFILES)}, got {name!r}")
    text = path.read_text(encoding="utf-8")
    m = _LINE.search(text)
    if m is None:
        new = f"profile: {name}\n" + text
    elif m.group(1) == name:
        return False
    else:
        comment = f"  {m.group(2)}" if m.group(2) else ""
        new = text[: m.start()] + f"profile: {name}{comment}" + text[m.end():]
    write_text(path, new)
    return True


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m pipeline.profile PARAMS NAME", file=sys.stderr)
        return 2
    try:
        changed = set_profile(Path(args[0]), args[1])
    except (ValueError, OSError) as exc:
        print(f"profile: error: {exc}", file=sys.stderr)
        return 2
    if changed:
        print(f"profile: {args[0]} now selects profile {args[1]!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
