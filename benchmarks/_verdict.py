"""Targets and their verdicts, the statistics behind a claim, and the JSON line every
benchmark ends with.

A verdict is a plain dict, ``{"target": name, "value": v, "op": "<=", "bound": b,
"unit": u, "pass": bool}``; ``evaluate`` recomputes "pass" from value, op and bound,
so that ``run_all`` judges every target itself instead of trusting the flag. A value
that is None or not finite never passes. ``claim`` turns an "A beats B" statement
into a verdict on the paired difference: it passes only when the mean difference is
on the right side of the bound by more than ``z`` standard errors.

    from _verdict import check, claim, finish
    v = [check("AAS step (s)", 0.011, "<=", 0.012, "s"), claim("aas - lse @30", a - b, ">=", 0.0)]
    finish({"benchmark": "aas_step", "ours": 0.011, ...}, v)   # prints the verdicts, then the JSON line
"""
from __future__ import annotations

import json
import math
import operator
from typing import Sequence

import numpy as np

OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def evaluate(v: dict) -> bool:
    """Whether verdict ``v`` holds: its value compared with its bound by its op."""
    op = OPS.get(v.get("op"))
    value, bound = v.get("value"), v.get("bound")
    if v.get("op") == "is":                               # a boolean figure: value is bound
        return isinstance(value, bool) and value is bound
    return bool(op is not None and _finite(value) and _finite(bound) and op(value, bound))


def check(target: str, value, op: str, bound, unit: str = "", note: str = "") -> dict:
    """The verdict on one target: ``value op bound`` (op one of <=, >=, <, >, or "is" for a
    boolean figure)."""
    if op not in OPS and op != "is":
        raise ValueError(f"unknown comparison {op!r}: use one of {sorted(OPS)} or 'is'")
    v = {"target": target, "value": _clean(value), "op": op, "bound": bound, "unit": unit}
    if note:
        v["note"] = note
    v["pass"] = evaluate(v)
    return v


def mean_se(x: Sequence[float]) -> tuple[float, float]:
    """(mean, standard error of the mean); se is nan with fewer than 2 values."""
    a = np.asarray(x, dtype=float).ravel()
    if a.size == 0:
        return float("nan"), float("nan")
    return float(a.mean()), (float(a.std(ddof=1) / np.sqrt(a.size)) if a.size > 1 else float("nan"))


def paired(a: Sequence[float], b: Sequence[float]) -> dict:
    """Paired difference a - b over the same cases: {"diff", "se", "n"}."""
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired difference needs equal lengths, got {a.size} and {b.size}")
    m, se = mean_se(a - b)
    return {"diff": m, "se": se, "n": int(a.size)}


def claim(target: str, diff: Sequence[float], op: str, bound: float = 0.0, z: float = 1.0,
          unit: str = "") -> dict:
    """Verdict on "A beats B" from the per-case paired differences ``diff`` (A - B): the
    mean difference minus (for >=, >) or plus (for <=, <) z standard errors compared with
    ``bound``. With one case the standard error is taken as 0 (reported as nan)."""
    m, se = mean_se(diff)
    margin = (0.0 if not math.isfinite(se) else z * se) * (-1.0 if op in (">=", ">") else 1.0)
    v = check(target, m + margin if math.isfinite(m) else m, op, bound, unit,
              note=f"paired difference {m:+.4g} ± {se:.2g} (se, n = {np.size(diff)}); judged at "
                   f"mean {'-' if op in ('>=', '>') else '+'} {z:g} se")
    v["diff"], v["se"], v["n"] = _clean(m), _clean(se), int(np.size(diff))
    return v


def _clean(x):
    """JSON-safe figure: numpy scalars to Python, nan / inf to None."""
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    return x


def line(v: dict) -> str:
    """One printed line of a verdict: "met" or "MISSED"."""
    value = v["value"]
    shown = f"{value:.4g}" if _finite(value) else str(value)
    return f"  target {v['target']}: {shown} {v['op']} {v['bound']} {v.get('unit', '')} -> " \
           f"{'met' if v['pass'] else 'MISSED'}"


def finish(out: dict, verdicts: list[dict]) -> None:
    """Print every verdict (a missed target as MISSED), then ``out`` with the verdicts and the
    overall "pass" (every target met; None for a benchmark without targets) as the last
    line, JSON."""
    print("verdicts:" if verdicts else "verdicts: none (no targets)")
    for v in verdicts:
        print(line(v))
    out["verdicts"] = verdicts
    out["pass"] = all(evaluate(v) for v in verdicts) if verdicts else None
    print(json.dumps(_json_safe(out)))


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    return _clean(x)
