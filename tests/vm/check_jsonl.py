#!/usr/bin/env python3
"""Checks a `digiteyes track` output strictly (run by guest_checks.sh in the VM).

usage: check_jsonl.py FILE MIN_LINES [EXACT_LINES]

Every line must end with a newline and be a JSON object with an integer
`frame` (strictly increasing), a `state` object and a finite, non-negative
`latency_ms` (capture timestamp -> result published). Prints one line:
"N complete lines, frames A..B, latency_ms mean M max X" and exits 0, or the
first problem and exits 1.
"""
import json
import math
import sys


def main():
    path, min_lines = sys.argv[1], int(sys.argv[2])
    exact = int(sys.argv[3]) if len(sys.argv) > 3 else None
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        print(f"{path}: cannot read: {e}")
        return 1
    if data and not data.endswith(b"\n"):
        print(f"{path}: the last line is incomplete (no newline)")
        return 1
    frames, lat = [], []
    for n, raw in enumerate(data.splitlines(), 1):
        try:
            rec = json.loads(raw)
        except ValueError as e:
            print(f"{path}:{n}: not valid JSON: {e}")
            return 1
        if not isinstance(rec, dict) or not isinstance(rec.get("frame"), int) or not isinstance(rec.get("state"), dict):
            print(f"{path}:{n}: not a tracking line (frame, state)")
            return 1
        if frames and rec["frame"] <= frames[-1]:
            print(f"{path}:{n}: frame {rec['frame']} does not increase (previous {frames[-1]})")
            return 1
        v = rec.get("latency_ms")
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            print(f"{path}:{n}: latency_ms missing or invalid ({v!r})")
            return 1
        frames.append(rec["frame"])
        lat.append(float(v))
    if len(frames) < min_lines or (exact is not None and len(frames) != exact):
        want = f"exactly {exact}" if exact is not None else f"at least {min_lines}"
        print(f"{path}: {len(frames)} lines, expected {want}")
        return 1
    if not frames:
        print(f"{path}: 0 complete lines")
        return 0
    print(f"{len(frames)} complete lines, frames {frames[0]}..{frames[-1]}, "
          f"latency_ms mean {sum(lat) / len(lat):.1f} max {max(lat):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
