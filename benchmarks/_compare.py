"""Helper of the benchmarks: how far two runs' rows (lists of dicts) are apart."""

import math


def largest_relative_change(new: list[dict], old: list[dict], label: str | None = None) -> str:
    """``"<rel> (<where>: <key> <old> -> <new>)"``: the float value that moved most, relatively."""
    worst, where = 0.0, "none"
    for a, b in zip(new, old, strict=True):
        for k, va in a.items():
            vb = b[k]
            if isinstance(va, float) and isinstance(vb, float) and math.isfinite(vb) and vb != 0:
                rel = abs(va - vb) / abs(vb)
                if rel > worst:
                    tag = f"{a.get(label)}: " if label else ""
                    worst, where = rel, f"{tag}{k} {vb:.6g} -> {va:.6g}"
    return f"{worst:.2e} ({where})"
