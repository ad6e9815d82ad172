"""Download one pinned file for the Windows build and check its SHA-256 before anything uses it.

    python packaging/windows/fetch.py URL SHA256 OUT

CI's Windows workflow (.github/workflows/windows.yml) calls this once per download. The file is
written to OUT only when its SHA-256 matches; a mismatch deletes it and fails. A hash that is not
yet known is written as ``UNPINNED``: the download is then refused too (fail closed), and the hash it
computed is printed for a maintainer to check against the publisher and pin in the workflow.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import urllib.request
from pathlib import Path

UNPINNED = "UNPINNED"
"""The placeholder for a hash nobody has checked yet: never accepted."""

CHUNK = 1 << 20


def is_pinned_sha256(value: str) -> bool:
    """A SHA-256 written as 64 hex digits (any case)."""
    return re.fullmatch(r"[0-9a-fA-F]{64}", value or "") is not None


def fetch(url: str, sha256: str, out: Path) -> str:
    """Download `url` to `out` if its SHA-256 is `sha256`; return the computed hash, raise on any other."""
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".part")
    digest = hashlib.sha256()
    with urllib.request.urlopen(url, timeout=120) as response, open(partial, "wb") as f:
        while block := response.read(CHUNK):
            digest.update(block)
            f.write(block)
    got = digest.hexdigest()
    if not is_pinned_sha256(sha256):
        partial.unlink()
        raise ValueError(
            f"{url}: no SHA-256 pinned (got {sha256!r}). It downloaded with SHA-256 {got}: check it "
            "against the publisher's release page and pin it in .github/workflows/windows.yml."
        )
    if got != sha256.lower():
        partial.unlink()
        raise ValueError(f"{url}: SHA-256 is {got}, pinned {sha256.lower()}: refused (changed or damaged).")
    os.replace(partial, out)
    return got


def main(argv: list[str] | None = None) -> int:
    """Command line: URL SHA256 OUT; exit 1 with one line when the file is refused."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3:
        print("usage: fetch.py URL SHA256 OUT", file=sys.stderr)
        return 2
    url, sha256, out = args
    try:
        got = fetch(url, sha256, Path(out))
    except (ValueError, OSError) as exc:
        print(f"fetch: {exc}", file=sys.stderr)
        return 1
    print(f"fetch: {Path(out).name} SHA-256 {got} (pinned, matches)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
